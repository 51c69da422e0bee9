"""The engine end to end on a synthetic room: convergence, frames, live tiles, exports, modes."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from backend.slam.engine import SlamEngine
from backend.slam.geometry import SensorGeometry
from backend.slam.loop_closure import LoopClosureSettings
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose
from backend.slam.settings import SlamSettings


def position_errors(engine: SlamEngine, run: list[Observation]) -> tuple[np.ndarray, np.ndarray]:
    slam, odom = [], []
    for o in run:
        e = engine.update(o)
        assert o.truth is not None
        slam.append(math.hypot(e.best_pose.x - o.truth.x, e.best_pose.y - o.truth.y))
        odom.append(math.hypot(o.odom.x - o.truth.x, o.odom.y - o.truth.y))
    return np.array(slam), np.array(odom)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


@pytest.mark.parametrize("particles", [30, 100])
def test_rbpf_tracks_the_room_much_better_than_odometry(
    room_run: list[Observation], ir_sensor: SensorGeometry, particles: int
) -> None:
    engine = SlamEngine(ir_sensor, SlamSettings(particles=particles, seed=0))
    slam, odom = position_errors(engine, room_run)
    assert rms(slam) < 0.035  # odometry alone: about 0.055
    assert rms(slam) < 0.6 * rms(odom)
    assert slam[-1] < 0.05


def test_single_map_mode_runs_with_one_shared_map(
    room_run: list[Observation], ir_sensor: SensorGeometry
) -> None:
    single = SlamEngine(ir_sensor, SlamSettings(particles=30, mode="single", seed=0))
    rbpf = SlamEngine(ir_sensor, SlamSettings(particles=30, seed=0))
    slam, odom = position_errors(single, room_run[:80])
    position_errors(rbpf, room_run[:80])
    assert rms(slam) < rms(odom)
    assert single.memory_bytes_per_particle() < rbpf.memory_bytes_per_particle()


def test_map_frame_starts_at_the_first_odometry_pose(
    run_factory: Callable[..., list[Observation]], ir_sensor: SensorGeometry
) -> None:
    plain = run_factory(seed=5, laps=1)[:30]
    shifted = run_factory(seed=5, laps=1, start_odom=Pose(5.0, -2.0, 1.0))[:30]
    a = SlamEngine(ir_sensor, SlamSettings(particles=20, seed=3))
    b = SlamEngine(ir_sensor, SlamSettings(particles=20, seed=3))
    first = b.update(shifted[0])
    assert first.best_pose == Pose(0.0, 0.0, 0.0) and first.step == 0
    a.update(plain[0])
    for p, s in zip(plain[1:], shifted[1:], strict=True):
        ea, eb = a.update(p), b.update(s)
        np.testing.assert_allclose(np.array(ea.best_pose), np.array(eb.best_pose), atol=1e-6)


def test_changed_tiles_keep_a_client_copy_equal_to_the_best_map(
    room_run: list[Observation], ir_sensor: SensorGeometry
) -> None:
    # Few particles and a high resampling threshold make the best particle switch often.
    engine = SlamEngine(ir_sensor, SlamSettings(particles=8, resample_threshold=0.9, seed=2))
    client: dict[tuple[int, int], np.ndarray] = {}
    switches = 0
    previous_best = None
    for k, o in enumerate(room_run[:70]):
        estimate = engine.update(o)
        if k % 3 == 1:  # pulled per frame, not per step: any steps in between make one delta
            continue
        tiles = engine.changed_tiles()
        for tile in tiles:
            assert tile.cells.dtype == np.uint8 and tile.cells.shape == (32, 32)
            assert tile.origin_xy_m == pytest.approx((tile.tx * 0.32, tile.ty * 0.32))
            client[(tile.tx, tile.ty)] = tile.cells
        truth = {(t.tx, t.ty): t.cells for t in engine.full_map_tiles()}
        for key, cells in client.items():
            expected = truth.get(key, np.full((32, 32), 255, dtype=np.uint8))
            np.testing.assert_array_equal(cells, expected)
        assert truth.keys() <= client.keys()
        if previous_best is not None and estimate.best_index != previous_best:
            switches += 1
        previous_best = estimate.best_index
    assert switches > 5
    # Later updates send only the tiles that changed, not the whole map.
    assert len(tiles) < len(client)
    assert engine.changed_tiles() == []  # nothing changed since the last call


@pytest.mark.parametrize("min_travel_m", [0.0, 0.15])
def test_the_live_path_rows_rebuild_the_best_particles_path_at_every_step(
    room_run: list[Observation], ir_sensor: SensorGeometry, min_travel_m: float
) -> None:
    """A client that truncates at path_from and appends the rows holds, after every update,
    exactly best_trajectory(); and a switch of the best particle rewrites only a tail."""
    settings = SlamSettings(particles=8, resample_threshold=0.9, seed=2, min_travel_m=min_travel_m)
    engine = SlamEngine(ir_sensor, settings)
    client = np.zeros((0, 4))
    rewritten = []
    for k, o in enumerate(room_run[:70]):
        estimate = engine.update(o)
        assert 0 <= estimate.path_from <= k
        assert estimate.path.shape == (k + 1 - estimate.path_from, 4)
        client = np.vstack([client[: estimate.path_from], estimate.path])
        np.testing.assert_allclose(client, engine.best_trajectory(), atol=1e-12)
        np.testing.assert_allclose(client[-1, 1:], tuple(estimate.best_pose), atol=1e-12)
        rewritten.append(k - estimate.path_from)
    assert max(rewritten) > 0  # the best particle's path did change behind the robot
    assert min(rewritten[20:]) == 0 and np.median(rewritten) < 35  # but mostly only the tail


def test_settling_free_space_makes_the_live_map_the_exported_one(
    room_run: list[Observation], ir_sensor: SensorGeometry
) -> None:
    """After a run the live map (drawn from whichever particle was best at each step) differs
    from the export (everything along the final best path); settling makes them equal, and the
    tiles it returns bring a viewer's copy there."""
    engine = SlamEngine(ir_sensor, SlamSettings(particles=8, resample_threshold=0.9, seed=2))
    client: dict[tuple[int, int], np.ndarray] = {}
    for o in room_run[:70]:
        engine.update(o)
        for tile in engine.changed_tiles():
            client[(tile.tx, tile.ty)] = tile.cells
    exported = engine.best_map(rebuild=True)
    assert not np.array_equal(engine.best_map(rebuild=False).log_odds, exported.log_odds)
    tiles = engine.settle_free_space()
    for tile in tiles:
        client[(tile.tx, tile.ty)] = tile.cells
    live = engine.best_map(rebuild=False)
    assert live.origin_xy_m == exported.origin_xy_m
    np.testing.assert_array_equal(live.log_odds, exported.log_odds)
    np.testing.assert_array_equal(engine.best_map(rebuild=True).log_odds, exported.log_odds)
    truth = {(t.tx, t.ty): t.cells for t in engine.full_map_tiles()}
    for key, cells in client.items():
        np.testing.assert_array_equal(cells, truth.get(key, np.full((32, 32), 255, np.uint8)))
    assert truth.keys() <= client.keys()
    # The next update sends only what it changes again, not the whole map.
    engine.update(room_run[70])
    assert len(engine.changed_tiles()) < len(truth)


def test_estimate_fields(room_run: list[Observation], ir_sensor: SensorGeometry) -> None:
    engine = SlamEngine(ir_sensor, SlamSettings(particles=25, seed=0))
    for o in room_run[:20]:
        e = engine.update(o)
    assert e.step == 19 and e.t == room_run[19].t
    assert e.particles.shape == (25, 4)
    assert e.particles[:, 3].sum() == pytest.approx(1.0)
    assert 1.0 <= e.effective_sample_size <= 25.0
    assert e.covariance.shape == (3, 3)
    np.testing.assert_allclose(e.covariance, e.covariance.T)
    assert (np.linalg.eigvalsh(e.covariance) > -1e-12).all()
    assert e.scan_points_m.shape == (36, 2)
    returned = np.isfinite(room_run[19].ranges_m)
    assert (
        np.isnan(e.scan_points_m[~returned]).all() and np.isfinite(e.scan_points_m[returned]).all()
    )
    assert abs(e.mean_pose.x - e.best_pose.x) < 0.05


def test_best_map_is_a_dense_grid_with_walls_where_the_room_has_them(
    room_run: list[Observation], ir_sensor: SensorGeometry, room: object
) -> None:
    engine = SlamEngine(ir_sensor, SlamSettings(particles=30, seed=0))
    for o in room_run:
        engine.update(o)
    grid = engine.best_map()
    log_odds, origin, res = grid.to_grid()
    assert res == 0.01 and log_odds.ndim == 2
    occupied = grid.occupied_points_m()
    assert len(occupied) > 300
    # Map frame = truth frame here (both start at the first pose): occupied cells lie on walls.
    x, y = occupied[:, 0], occupied[:, 1]
    near_wall = np.zeros(len(x), dtype=bool)
    for dx in (-0.03, 0.0, 0.03):
        for dy in (-0.03, 0.0, 0.03):
            near_wall |= room.is_wall(x + dx, y + dy)  # type: ignore[attr-defined]
    assert near_wall.mean() > 0.95
    assert len(grid.free_points_m()) > 10 * len(occupied)
    # The origin is the lower-left corner: the first pose (0, 0) lies inside the grid.
    rows, cols = log_odds.shape
    assert origin[0] <= 0 < origin[0] + cols * res and origin[1] <= 0 < origin[1] + rows * res
    traj = grid.trajectory
    assert traj.shape == (len(room_run), 4)
    np.testing.assert_array_equal(traj[:, 0], [o.t for o in room_run])
    np.testing.assert_allclose(traj[0, 1:], 0.0)
    live = engine.best_map(rebuild=False)
    assert (live.classes() == 1).sum() > 0.5 * len(occupied)


def test_small_motions_are_not_processed_until_enough_travel(ir_sensor: SensorGeometry) -> None:
    engine = SlamEngine(ir_sensor, SlamSettings(particles=10, min_travel_m=0.1, min_turn_rad=0.5))
    scan = np.full(36, 0.5)
    assert engine.update(Observation(0.0, Pose(0.0, 0.0, 0.0), scan)).processed
    e = engine.update(Observation(1.0, Pose(0.05, 0.0, 0.0), scan))
    assert not e.processed and e.best_pose.x == pytest.approx(0.05)
    assert engine.update(Observation(2.0, Pose(0.12, 0.0, 0.0), scan)).processed
    traj = engine.best_trajectory()
    assert traj.shape == (3, 4) and traj[1, 1] == pytest.approx(0.05)


def test_settings_validate_and_choose_laser_defaults() -> None:
    with pytest.raises(ValueError):
        SlamSettings(mode="fastslam2")
    with pytest.raises(ValueError):
        SlamSettings(particles=0)
    laser = SensorGeometry(
        "carmen-flaser", tuple(np.linspace(-math.pi / 2, math.pi / 2, 180)), 50.0
    )
    assert SlamSettings.for_sensor(laser).resolution_m == 0.05
    ir = SensorGeometry("ir", (0.0,), 0.7)
    assert SlamSettings.for_sensor(ir, particles=7) == SlamSettings(particles=7)


def test_wrong_beam_count_is_rejected(ir_sensor: SensorGeometry) -> None:
    engine = SlamEngine(ir_sensor, SlamSettings(particles=3))
    with pytest.raises(ValueError, match="36 beams"):
        engine.update(Observation(0.0, Pose(0.0, 0.0, 0.0), np.ones(5)))


def test_a_travel_threshold_alone_skips_small_turns_too(ir_sensor: SensorGeometry) -> None:
    """min_turn_rad = 0 is "no turn threshold", not "every turn is enough"."""
    engine = SlamEngine(ir_sensor, SlamSettings(particles=5, min_travel_m=0.1))
    scan = np.full(36, 0.5)
    engine.update(Observation(0.0, Pose(0.0, 0.0, 0.0), scan))
    assert not engine.update(Observation(1.0, Pose(0.02, 0.0, 0.3), scan)).processed
    assert engine.update(Observation(2.0, Pose(0.11, 0.0, 0.3), scan)).processed
    assert engine.processed_count == 2 and engine.step_count == 3
    turns = SlamEngine(ir_sensor, SlamSettings(particles=5, min_turn_rad=0.2))
    turns.update(Observation(0.0, Pose(0.0, 0.0, 0.0), scan))
    assert not turns.update(Observation(1.0, Pose(0.5, 0.0, 0.1), scan)).processed
    assert turns.update(Observation(2.0, Pose(0.5, 0.0, -0.25), scan)).processed


# The room laid into a world frame: the robot's first pose (the room's origin) is START there.
START = Pose(1.3, -0.7, 0.9)


def on_room_walls(room: object, world_points: np.ndarray, within_m: float = 0.03) -> np.ndarray:
    """Whether world points placed back into the room (relative to START) lie near its walls."""
    c, s = math.cos(START.theta), math.sin(START.theta)
    dx, dy = world_points[:, 0] - START.x, world_points[:, 1] - START.y
    x, y = c * dx + s * dy, -s * dx + c * dy
    near = np.zeros(len(x), dtype=bool)
    for ox in (-within_m, 0.0, within_m):
        for oy in (-within_m, 0.0, within_m):
            near |= room.is_wall(x + ox, y + oy)  # type: ignore[attr-defined]
    return near


def test_a_start_pose_puts_the_map_in_the_world_frame(
    room_run: list[Observation], ir_sensor: SensorGeometry, room: object
) -> None:
    """The first odometry pose lands at start_pose, whatever the odometry says, and every pose,
    map cell and trajectory row is then in that frame: walls where the world has them."""
    engine = SlamEngine(ir_sensor, SlamSettings(particles=30, seed=0), start_pose=START)
    first = engine.update(room_run[0])
    assert engine.start_pose == START
    for pose in (first.best_pose, first.odometry, first.mean_pose):
        np.testing.assert_allclose(np.array(pose), np.array(START), atol=1e-12)
    np.testing.assert_array_equal(first.particles[:, :3], np.tile(np.array(START), (30, 1)))
    errors = []
    for o in room_run[1:]:
        estimate = engine.update(o)
        assert o.truth is not None
        truth = compose(START, o.truth)
        errors.append(math.hypot(estimate.best_pose.x - truth.x, estimate.best_pose.y - truth.y))
    assert rms(np.array(errors)) < 0.035  # as well as from the origin
    for grid in (engine.best_map(rebuild=False), engine.best_map()):
        occupied = grid.occupied_points_m()
        assert len(occupied) > 300 and on_room_walls(room, occupied).mean() > 0.95
        rows, cols = grid.shape
        assert grid.origin_xy_m[0] <= START.x < grid.origin_xy_m[0] + cols * grid.resolution_m
        assert grid.origin_xy_m[1] <= START.y < grid.origin_xy_m[1] + rows * grid.resolution_m
    np.testing.assert_allclose(engine.best_trajectory()[0, 1:], np.array(START), atol=1e-12)
    # The live tiles too: the one under the start pose is known free space.
    size_m = 32 * 0.01
    tx, ty = math.floor(START.x / size_m), math.floor(START.y / size_m)
    tile = next(t for t in engine.full_map_tiles() if (t.tx, t.ty) == (tx, ty))
    col = int((START.x - tx * size_m) / 0.01)
    row = 31 - int((START.y - ty * size_m) / 0.01)
    assert tile.cells[row, col] < 127  # rows-down: round(254 p(occupied)), 255 unknown


def test_loop_closure_keeps_the_start_pose(
    room_run: list[Observation], ir_sensor: SensorGeometry, room: object
) -> None:
    """The pose graph holds the first pose where the map frame put it."""
    settings = SlamSettings(particles=20, seed=1, loop_closure=LoopClosureSettings())
    engine = SlamEngine(ir_sensor, settings, start_pose=START)
    for o in room_run:
        engine.update(o)
    path = engine.final_path()
    np.testing.assert_allclose(path[0], np.array(START), atol=1e-12)
    occupied = engine.best_map().occupied_points_m()
    assert on_room_walls(room, occupied).mean() > 0.95


def test_the_default_start_pose_is_the_origin(
    room_run: list[Observation], ir_sensor: SensorGeometry
) -> None:
    """Starting at (0, 0, 0) explicitly changes nothing, bit for bit."""
    implicit = SlamEngine(ir_sensor, SlamSettings(particles=10, seed=4))
    explicit = SlamEngine(ir_sensor, SlamSettings(particles=10, seed=4), Pose(0.0, 0.0, 0.0))
    for o in room_run[:40]:
        a, b = implicit.update(o), explicit.update(o)
        np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(implicit.best_map().log_odds, explicit.best_map().log_odds)
