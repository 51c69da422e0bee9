"""Ray traversal and the inverse sensor model: free along beams, occupied at their ends."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.slam.geometry import SensorGeometry
from backend.slam.occupancy_mapping import (
    UNKNOWN_BYTE,
    InverseSensorModel,
    display_bytes,
    free_cells,
    integrate_hits,
    integrate_scan,
    redundant_beam_stride,
    traverse_cells,
)
from backend.slam.tile_map import TiledMaps


def cells_of(x0: float, y0: float, x1: float, y1: float, res: float = 1.0) -> list[tuple[int, int]]:
    seg, ix, iy = traverse_cells(
        np.array([x0]), np.array([y0]), np.array([x1]), np.array([y1]), res
    )
    assert (seg == 0).all()
    return list(zip(ix.tolist(), iy.tolist(), strict=True))


def brute_force(x0: float, y0: float, x1: float, y1: float) -> set[tuple[int, int]]:
    t = np.linspace(0, 1, 200001)
    return set(
        zip(
            np.floor(x0 + t * (x1 - x0)).astype(int).tolist(),
            np.floor(y0 + t * (y1 - y0)).astype(int).tolist(),
            strict=True,
        )
    )


def test_axis_aligned_ray_marks_exactly_its_row() -> None:
    assert cells_of(0.5, 0.5, 4.5, 0.5) == [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)]
    assert cells_of(0.5, 0.5, -2.5, 0.5) == [(0, 0), (-1, 0), (-2, 0), (-3, 0)]
    assert cells_of(0.5, -0.5, 0.5, -3.2) == [(0, -1), (0, -2), (0, -3), (0, -4)]


def test_exact_diagonal_skips_cells_touched_only_at_a_corner() -> None:
    assert cells_of(0.5, 0.5, 3.5, 3.5) == [(0, 0), (1, 1), (2, 2), (3, 3)]


def test_shallow_rays_match_a_dense_sampling_in_order() -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        x0, y0, x1, y1 = rng.uniform(-6, 6, 4)
        cells = cells_of(x0, y0, x1, y1)
        assert len(cells) == len(set(cells))
        assert set(cells) == brute_force(x0, y0, x1, y1)
        steps = np.abs(np.diff(np.array(cells), axis=0)).sum(axis=1)
        assert (steps == 1).all()  # 4-connected: each step enters a neighbouring cell


def test_many_rays_at_once_equal_one_by_one() -> None:
    rng = np.random.default_rng(1)
    x0, y0, x1, y1 = rng.uniform(-3, 3, (4, 12))
    seg, ix, iy = traverse_cells(x0, y0, x1, y1, 0.25)
    for k in range(12):
        one = cells_of(x0[k], y0[k], x1[k], y1[k], 0.25)
        assert list(zip(ix[seg == k].tolist(), iy[seg == k].tolist(), strict=True)) == one


SENSOR = SensorGeometry("ir", (0.0, math.pi / 2, math.pi), max_range_m=0.5, noise_sd_m=0.01)


def test_scan_marks_free_path_and_occupied_end_and_no_return_clears_to_range() -> None:
    maps, free = TiledMaps(1, 0.1, 8), TiledMaps(1, 0.1, 8)
    model = InverseSensorModel()
    ranges = np.array([0.37, np.nan, 0.22])  # ahead hits, left sees nothing, behind hits
    pose = np.array([0.05, 0.05, 0.0])
    for _ in range(2):
        integrate_scan(maps, 0, pose, ranges, SENSOR, model, free_layer=free)
    level = maps.dense(0, (-4, -1, 7, 8)) + free.dense(0, (-4, -1, 7, 8))  # rows up, ix from -4

    def at(ix: int, iy: int) -> float:
        return float(level[iy + 1, ix + 4])

    assert at(4, 0) == pytest.approx(2 * model.log_odds_hit)  # end at x = 0.42: cell 4
    assert at(4, 0) >= model.occupied_log_odds
    assert all(at(ix, 0) < 0 for ix in (1, 2, 3))  # ahead, free before the end
    assert all(at(0, iy) < 0 for iy in range(1, 5))  # no return: free up to 0.5 m ...
    assert at(0, 6) == 0.0 and not (level > 0)[:, 4].any()  # ... nothing occupied on that side
    assert at(-2, 0) > 0 and at(-1, 0) < 0  # behind: 0.05 - 0.22 = -0.17 is in cell -2
    assert at(5, 0) == 0.0 and at(6, 3) == 0.0  # beyond the end and off the beams: unknown


def test_one_hit_stays_below_occupied_two_hits_exceed() -> None:
    model = InverseSensorModel()
    assert model.log_odds_hit < model.occupied_log_odds <= 2 * model.log_odds_hit
    maps = TiledMaps(1, 0.1, 8)
    ranges = np.array([0.35, np.nan, np.nan])
    # Two beams of one scan ending in one cell count once.
    twin = SensorGeometry("ir", (0.0, 0.01), max_range_m=0.5)
    integrate_hits(maps, np.array([0]), np.zeros((1, 3)), np.array([0.35, 0.35]), twin, model)
    assert float(maps.dense(0, (3, 0, 4, 1))[0, 0]) == pytest.approx(model.log_odds_hit)
    integrate_hits(maps, np.array([0]), np.zeros((1, 3)), ranges, SENSOR, model)
    assert float(maps.dense(0, (3, 0, 4, 1))[0, 0]) >= model.occupied_log_odds


def test_a_beam_through_a_strong_wall_clears_nothing() -> None:
    maps = TiledMaps(1, 0.1, 8)
    model = InverseSensorModel()
    maps.add(np.array([0]), np.array([2]), np.array([0]), 3.0)  # a wall at x in [0.2, 0.3)
    through = np.array([0.75, np.nan, np.nan])  # an IR outlier reading past the wall
    fx, fy = free_cells(
        np.array([0.05, 0.05, 0.0]), through, SENSOR, 0.1, model, evidence=(maps, 0)
    )
    cells = set(zip(fx.tolist(), fy.tolist(), strict=True))
    assert not any(iy == 0 and ix > 0 for ix, iy in cells)  # the beam ahead cleared nothing
    assert (0, 3) in cells  # the no-return beam to the left still clears
    # A beam that ends just behind the wall (within the guard zone) is a normal reading.
    near = np.array([0.28, np.nan, np.nan])
    fx, fy = free_cells(np.array([0.05, 0.05, 0.0]), near, SENSOR, 0.1, model, evidence=(maps, 0))
    assert (1, 0) in set(zip(fx.tolist(), fy.tolist(), strict=True))


def test_particle_hits_go_to_each_particles_own_map() -> None:
    maps = TiledMaps(2, 0.1, 8)
    poses = np.array([[0.05, 0.05, 0.0], [0.05, 1.05, 0.0]])
    integrate_hits(
        maps,
        np.array([0, 1]),
        poses,
        np.array([0.37, np.nan, np.nan]),
        SENSOR,
        InverseSensorModel(),
    )
    assert maps.lookup(
        np.array([0, 1, 0, 1]), np.array([4, 4, 4, 4]), np.array([0, 0, 10, 10])
    ).tolist() == [pytest.approx(0.85), 0.0, 0.0, pytest.approx(0.85)]


def test_display_bytes_reserve_255_for_unknown() -> None:
    out = display_bytes(np.array([0.0, 10.0, -10.0, 0.85], dtype=np.float32))
    assert out.dtype == np.uint8
    assert out[0] == UNKNOWN_BYTE and out[1] == 254 and out[2] == 0 and 150 < out[3] < 200


def test_dense_laser_beams_are_traced_with_a_stride_and_sparse_ones_all() -> None:
    dense = SensorGeometry("urg", tuple(np.linspace(-2.09, 2.09, 682)), 4.0)
    sparse = SensorGeometry("ir", tuple(np.radians(np.arange(0, 360, 10))), 0.7)
    assert redundant_beam_stride(dense, 0.05, 4.0) == 2
    assert redundant_beam_stride(dense, 0.05, 1.0) == 8
    assert redundant_beam_stride(sparse, 0.01, 0.7) == 1


def test_a_beam_stride_traces_only_every_kth_beam() -> None:
    sensor = SensorGeometry("laser", (0.0, math.pi / 2, math.pi, -math.pi / 2), 1.0)
    model = InverseSensorModel()
    pose = np.array([0.05, 0.05, 0.0])
    ranges = np.array([0.5, 0.5, 0.5, 0.5])
    all_x, all_y = free_cells(pose, ranges, sensor, 0.1, model)
    x, y = free_cells(pose, ranges, sensor, 0.1, model, beam_stride=2)
    every = set(zip(all_x.tolist(), all_y.tolist(), strict=True))
    strided = set(zip(x.tolist(), y.tolist(), strict=True))
    # Beams 0 (+x) and 2 (-x) only: the row iy = 0, without the hit cells at ±0.5 m.
    assert strided == {(ix, 0) for ix in range(-4, 5)}
    assert strided < every
