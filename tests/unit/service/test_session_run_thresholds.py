"""Which scans a session's filter takes: a live robot (the simulator, here with a lidar)
stops to scan after each move, so every scan counts; a replayed laser log keeps the laser's
update thresholds (docs/slam_tuning.md, "Laser update thresholds")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from backend.links.replay_link import ReplayLink
from backend.links.sim_link import open_sim_link
from backend.logs.base import LogHeader
from backend.logs.jsonl import LogWriter
from backend.logs.open_log import open_log
from backend.service.session_run import SessionConfig, SessionRun, Source
from backend.sim.world import load_world
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose
from backend.slam.settings import UPDATE_THRESHOLDS

REPO = Path(__file__).resolve().parents[3]
LIDAR = SensorGeometry(
    "lidar", tuple(np.linspace(-math.pi, math.pi, 180, endpoint=False)), 8.0, noise_sd_m=0.01
)


def thresholds(run: SessionRun) -> tuple[float, float]:
    return run.engine.settings.min_travel_m, run.engine.settings.min_turn_rad


def test_a_simulated_lidar_session_filters_every_scan(tmp_path: Path) -> None:
    world = load_world(REPO / "sim_worlds" / "office.yaml")
    link = open_sim_link(world, sensor_kind="lidar", seed=1)
    source = Source(link=link, policy=None, world=world, world_id="office")
    run = SessionRun("s1", SessionConfig(world_id="office", sensor="lidar"), source, tmp_path / "a")
    assert thresholds(run) == (0.0, 0.0)
    assert run.engine.settings.scan_match_iterations > 0  # the rest of the laser defaults stay


def test_a_replayed_laser_log_keeps_the_laser_thresholds(tmp_path: Path) -> None:
    log_path = tmp_path / "lidar.jsonl"
    with log_path.open("w", encoding="utf-8") as stream:
        writer = LogWriter(stream, LogHeader(sensor=LIDAR, meta={"source": "test"}))
        for k in range(3):
            pose = Pose(0.05 * k, 0.0, 0.0)
            writer.write(Observation(t=0.1 * k, odom=pose, ranges_m=np.full(180, 2.0)))
    source = Source(link=ReplayLink(open_log(log_path)), policy=None, kind="replay")
    run = SessionRun("s2", SessionConfig(log_id="x", policy=None), source, tmp_path / "b")
    laser = UPDATE_THRESHOLDS["laser"]
    assert thresholds(run) == (laser.travel_m, laser.turn_rad) != (0.0, 0.0)
