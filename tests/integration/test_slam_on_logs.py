"""The SLAM engine on recorded data: a simulated EV3 run in a bundled world, and the Intel log.

Loose accuracy bounds only (the benchmark reports the real numbers); no timing.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from backend.bench import slam_accuracy as bench
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world
from backend.slam.grid_map import OccupancyGrid
from backend.slam.loop_closure import LoopClosureSettings
from backend.slam.pose import Pose, compose
from backend.slam.settings import SlamSettings

WORLD = BUNDLED_WORLDS_DIR / "labyrinth.yaml"


def test_rbpf_maps_the_labyrinth_better_than_dead_reckoning() -> None:
    slam_ates, dead_ates = [], []
    for seed in (1, 2, 3):
        sensor, observations, world = bench.record_sim_run(WORLD, steps=150, seed=seed)
        truth = np.array([o.truth for o in observations])
        start = Pose(*truth[0])
        settings = replace(SlamSettings.for_sensor(sensor), particles=30, seed=seed)
        result = bench.run_engine(sensor, settings, observations)
        xy = np.array([compose(start, Pose(x, y, th))[:2] for _, x, y, th in result.trajectory])
        dead = bench.dead_reckoning(observations).trajectory
        dead_xy = np.array([compose(start, Pose(x, y, th))[:2] for _, x, y, th in dead])
        slam_ates.append(bench.ate_m(xy, truth[:, :2]))
        dead_ates.append(bench.ate_m(dead_xy, truth[:, :2]))
        assert result.engine is not None
        alignment = bench.align_se2(xy, truth[:, :2])
        grid = result.engine.best_map()
        assert bench.map_precision(grid, world, start, alignment) > 0.9
        assert 0.05 < bench.map_coverage(grid, world, start, alignment) <= 1.0
    # Dead reckoning is sometimes lucky on one run; on average SLAM must be clearly better.
    assert max(slam_ates) < 0.06
    assert np.mean(slam_ates) < 0.6 * np.mean(dead_ates)


def test_loop_closure_repairs_a_loop_the_filter_missed() -> None:
    """In the loops world, recording seed 4, the robot is back near its start with more drift
    than the particles span; loop closure finds the place again, and both the path and the
    rebuilt map (its trajectory is the closed one) improve. Without the right-angle prior
    (as for a maze with slanted walls; with it the filter keeps its heading and closes this
    loop by itself, 2.3 cm instead of 6) and with the heading noise as measured (without the
    prior, the defaults' doubled heading noise is worse than the measured one)."""
    sensor, observations, world = bench.record_sim_run(
        BUNDLED_WORLDS_DIR / "loops.yaml", steps=300, seed=4
    )
    truth = np.array([o.truth for o in observations])
    start = Pose(*truth[0])
    results = {}
    for closing in (False, True):
        settings = replace(
            SlamSettings.for_sensor(sensor),
            seed=4,
            rectilinear_walls=False,
            alpha_rot_from_rot=0.02**2,
            alpha_rot_from_trans=0.033**2,
            loop_closure=LoopClosureSettings() if closing else None,
        )
        result = bench.run_engine(sensor, settings, observations)
        assert result.engine is not None
        grid = result.engine.best_map()
        np.testing.assert_array_equal(grid.trajectory, result.trajectory)
        xy = np.array([compose(start, Pose(x, y, th))[:2] for _, x, y, th in result.trajectory])
        alignment = bench.align_se2(xy, truth[:, :2])
        results[closing] = (
            bench.ate_m(xy, truth[:, :2]),
            bench.map_precision(grid, world, start, alignment),
            result.engine.loops_closed,
        )
    (ate_open, precision_open, _), (ate_closed, precision_closed, loops) = (
        results[False],
        results[True],
    )
    assert loops > 0
    assert ate_closed < 0.6 * ate_open
    assert precision_closed > precision_open


def test_rbpf_on_the_start_of_the_intel_log_beats_raw_odometry(intel_log: Path) -> None:
    assert Path(bench.INTEL_LOG) == intel_log
    sensor, observations, reference = bench.intel_observations(limit=200)
    ref = bench.reference_in_map_frame(reference)
    settings = replace(SlamSettings.for_sensor(sensor), particles=30, seed=1)
    result = bench.run_engine(sensor, settings, observations)
    slam_ate = bench.ate_m(result.trajectory[:, 1:3], ref[:, :2])
    odom_ate = bench.ate_m(bench.dead_reckoning(observations).trajectory[:, 1:3], ref[:, :2])
    assert slam_ate < 0.3
    assert slam_ate < odom_ate / 3


def test_map_placement_round_trips_and_a_true_map_scores_full_marks() -> None:
    """The metrics themselves: a map drawn from the true world, in the SLAM map frame,
    has precision 1 and covers the reachable free space it was drawn from."""
    world = load_world(WORLD)
    start = Pose(world.start.x, world.start.y, 0.0)  # axis-aligned: map cells are world cells
    rotation = np.array([[0.0, -1.0], [1.0, 0.0]])
    alignment = (rotation, np.array([0.3, -0.2]))
    points = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    back = bench.world_to_map(bench.map_to_world(points, start, alignment), start, alignment)
    np.testing.assert_allclose(back, points, atol=1e-12)
    # The true world as a map, in the map frame of a robot that started at `start`.
    res = world.resolution_m
    log_odds = np.where(np.asarray(world.occupied), 5.0, -5.0).astype(np.float32)
    origin = (world.origin[0] - start.x, world.origin[1] - start.y)
    grid = OccupancyGrid(log_odds, origin, res, 1.2, -0.35)
    assert bench.map_precision(grid, world, start) == 1.0
    assert bench.map_coverage(grid, world, start) == 1.0
    half = OccupancyGrid(
        np.where(np.arange(log_odds.shape[1]) < log_odds.shape[1] // 2, log_odds, 0.0).astype(
            np.float32
        ),
        origin,
        res,
        1.2,
        -0.35,
    )
    assert 0.2 < bench.map_coverage(half, world, start) < 0.8
    # Moved by 20 cm, most walls land in free space.
    assert bench.map_precision(grid, world, start, (np.eye(2), np.array([0.2, 0.0]))) < 0.6
