"""The ultrasonic turret's cones mapped as cones (backend/slam/cone_model.py): on recorded
simulator runs the filter beats dead reckoning clearly, its walls lie on the true walls and
it paints no free space beyond them. Loose bounds (the benchmark reports the real numbers)."""

from __future__ import annotations

import numpy as np
import pytest

from backend.bench import slam_accuracy as bench
from backend.sim.world import BUNDLED_WORLDS_DIR
from backend.slam.pose import Pose
from backend.slam.settings import SlamSettings


@pytest.mark.parametrize("world_name", ["loops"])  # the worst before cones: 8.7 cm, precision 0.65
def test_the_ultrasonic_turret_maps_better_than_dead_reckoning(world_name: str) -> None:
    slam_ates, dead_ates = [], []
    for seed in (1, 2):
        sensor, observations, world = bench.record_sim_run(
            BUNDLED_WORLDS_DIR / f"{world_name}.yaml",
            steps=150,
            seed=seed,
            sensor_kind="ultrasonic",
        )
        assert sensor.is_cone
        truth = np.array([o.truth for o in observations])
        start = Pose(*truth[0])
        settings = SlamSettings.for_sensor(sensor, particles=30, seed=seed)
        result = bench.run_engine(sensor, settings, observations)
        assert result.engine is not None
        xy = bench.in_world(start, result.trajectory)
        slam_ates.append(bench.ate_m(xy, truth[:, :2]))
        dead = bench.in_world(start, bench.dead_reckoning(observations).trajectory)
        dead_ates.append(bench.ate_m(dead, truth[:, :2]))
        alignment = bench.align_se2(xy, truth[:, :2])
        grid = result.engine.best_map()
        assert bench.map_precision(grid, world, start, alignment) > 0.85
        assert bench.false_free_share(grid, world, start, alignment) < 0.03
    assert max(slam_ates) < 0.08
    assert np.mean(slam_ates) < 0.6 * np.mean(dead_ates)
