"""The free layer kept between settles is exactly the one drawn scan by scan from scratch."""

from __future__ import annotations

import itertools
import math

import numpy as np

from backend.slam.engine import SlamEngine
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation
from backend.slam.occupancy_mapping import free_cells
from backend.slam.settings import SlamSettings
from backend.slam.settled_free_space import SettledFreeSpace, miss_values
from backend.slam.tile_map import TiledMaps


def drawn_scan_by_scan(
    path: np.ndarray,
    scans: list[np.ndarray],
    sensor: SensorGeometry,
    settings: SlamSettings,
    evidence: tuple[TiledMaps, int],
) -> TiledMaps:
    """The definition: every scan's free cells, in path order, into an empty layer."""
    model = settings.inverse_sensor_model()
    layer = settings.free_layer()
    for pose, ranges in zip(path, scans, strict=True):
        fx, fy = free_cells(pose, ranges, sensor, settings.resolution_m, model, evidence=evidence)
        layer.add(np.array(0), fx, fy, model.log_odds_miss, cells_unique=True)
    return layer


def assert_same_layer(got: TiledMaps, want: TiledMaps) -> None:
    assert got.tiles_of(0).keys() == want.tiles_of(0).keys()
    for tx, ty in want.tiles_of(0):
        np.testing.assert_array_equal(got.tile(0, tx, ty), want.tile(0, tx, ty))
    assert got.tile_bounds == want.tile_bounds  # the root grew the same way
    assert got.memory_bytes() == want.memory_bytes()


def test_the_values_are_those_of_repeated_misses_down_to_the_floor() -> None:
    settings = SlamSettings()
    values = miss_values(settings)
    assert values[0] == 0.0 and values[-1] == np.float32(settings.free_min_log_odds)
    layer = settings.free_layer()
    cell = np.zeros(1, dtype=np.int64)
    for m in range(1, values.size + 3):
        layer.add(np.array(0), cell, cell, settings.inverse_sensor_model().log_odds_miss)
        assert layer.tile(0, 0, 0)[0, 0] == values[min(m, values.size - 1)]


def test_settling_again_while_the_path_and_the_hits_change_gives_the_full_redraw(
    room_run: list[Observation], ir_sensor: SensorGeometry
) -> None:
    """Eight particles resampling often: between settles the best particle switches (its
    path changes behind the robot), new hits arrive, and scans are added."""
    settings = SlamSettings(particles=8, resample_threshold=0.9, seed=2)
    engine = SlamEngine(ir_sensor, settings)
    settled = SettledFreeSpace(ir_sensor, settings)
    scans: list[np.ndarray] = []
    paths: list[np.ndarray] = []
    for k, observation in enumerate(room_run):
        engine.update(observation)
        scans.append(np.asarray(observation.ranges_m, dtype=np.float64))
        if k % 9 == 8:
            path = engine.final_path()
            evidence = (engine._hits, engine._best_map_id())
            got = settled.update(path, scans, evidence)
            assert_same_layer(got, drawn_scan_by_scan(path, scans, ir_sensor, settings, evidence))
            paths.append(path)
    moved = [
        bool(np.any(before != after[: len(before)])) for before, after in itertools.pairwise(paths)
    ]
    assert any(moved)  # the incremental path was taken with poses that changed


def test_hits_that_start_blocking_old_rays_change_only_those_scans(
    ir_sensor: SensorGeometry,
) -> None:
    """A wall of strong hits put across rays drawn before blocks them; taking it away again
    unblocks them. Each time the kept layer equals the full redraw."""
    settings = SlamSettings(particles=1)
    hits = settings.hit_maps(1)
    scans = [np.full(ir_sensor.beam_count, np.nan) for _ in range(6)]  # free to the full range
    path = np.array([[0.1 * k, 0.0, 0.3 * k] for k in range(6)])
    settled = SettledFreeSpace(ir_sensor, settings)
    evidence = (hits, 0)
    first = settled.update(path, scans, evidence)
    assert_same_layer(first, drawn_scan_by_scan(path, scans, ir_sensor, settings, evidence))
    wall_y = np.arange(-60, 60)
    wall_x = np.full(wall_y.shape, 25)  # x = 0.25 m, across the rays of the first scans
    hits.add(np.array(0), wall_x, wall_y, 3.0)
    blocked = settled.update(path, scans, evidence)
    want = drawn_scan_by_scan(path, scans, ir_sensor, settings, evidence)
    assert_same_layer(blocked, want)
    assert not np.array_equal(
        first.dense(0, (0, -70, 96, 70)), blocked.dense(0, (0, -70, 96, 70))
    )  # the wall did block rays
    hits.add(np.array(0), wall_x, wall_y, -3.0)  # and is gone again
    assert_same_layer(
        settled.update(path, scans, evidence),
        drawn_scan_by_scan(path, scans, ir_sensor, settings, evidence),
    )


def test_a_path_that_moves_and_grows_gives_the_full_redraw(ir_sensor: SensorGeometry) -> None:
    settings = SlamSettings(particles=1)
    hits = settings.hit_maps(1)
    rng = np.random.default_rng(5)
    scans = [rng.uniform(0.1, 0.9, ir_sensor.beam_count) for _ in range(12)]
    path = np.array([[0.05 * k, 0.02 * k, math.radians(20 * k)] for k in range(12)])
    settled = SettledFreeSpace(ir_sensor, settings)
    for end, shift in ((8, 0.0), (10, 0.03), (12, -0.5)):
        moved = path[:end].copy()
        moved[end // 2 :, :2] += shift  # the later part of the path moves, as after a switch
        got = settled.update(moved, scans[:end], (hits, 0))
        want = drawn_scan_by_scan(moved, scans[:end], ir_sensor, settings, (hits, 0))
        assert_same_layer(got, want)
