"""The SLAM engine on recorded data: a simulated EV3 run in a bundled world, and the Intel log.

Loose accuracy bounds only (the benchmark reports the real numbers); no timing.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from backend.bench import slam_accuracy as bench
from backend.slam.engine import SlamSettings
from backend.slam.pose import Pose, compose

WORLD = bench.WORLDS_DIR / "labyrinth.yaml"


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
        assert bench.map_precision(result.engine, world, start, alignment) > 0.9
    # Dead reckoning is sometimes lucky on one run; on average SLAM must be clearly better.
    assert max(slam_ates) < 0.06
    assert np.mean(slam_ates) < 0.6 * np.mean(dead_ates)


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
