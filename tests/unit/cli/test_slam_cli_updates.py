"""The offline runner's update thresholds: a laser log is fast by default (the laser
thresholds of settings.UPDATE_THRESHOLDS), an IR log filters every scan, and
--linear-update / --angular-update win over both."""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from backend.cli import slam as slam_cli
from backend.logs.base import LogHeader
from backend.logs.jsonl import LogWriter
from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose
from backend.slam.settings import UPDATE_THRESHOLDS
from tests.support.box_scans import box_ranges

LIDAR = SensorGeometry(
    "lidar", tuple(np.linspace(-math.pi, math.pi, 180, endpoint=False)), 8.0, noise_sd_m=0.01
)
IR = SensorGeometry("ir", TURRET_ANGLES_RAD, max_range_m=0.7, noise_sd_m=0.01)
STEPS = 30
# 7 cm and 0.002 rad per scan, as exp1's 10 Hz laser on a rover driving straight on (7 cm:
# no round threshold is a multiple of it, so none is met by a hair's breadth).
STEP = Pose(0.07, 0.0, 0.002)


def filtered(threshold_m: float) -> int:
    """Scans a travel threshold lets through: the first, then one every ceil(threshold /
    step) steps (the path turns by 0.06 rad in all, below any turn threshold)."""
    return 1 + (STEPS - 1) // math.ceil(threshold_m / STEP.x)


def write_log(path: Path, sensor: SensorGeometry, step: Pose, half: tuple[float, float]) -> None:
    pose = Pose(-0.75 * half[0], 0.0, 0.0)
    with path.open("w", encoding="utf-8") as stream:
        writer = LogWriter(stream, LogHeader(sensor=sensor, meta={"source": "test"}))
        for k in range(STEPS):
            ranges = box_ranges(sensor, pose, *half)
            writer.write(Observation(t=0.1 * k, odom=pose, ranges_m=ranges, truth=pose))
            pose = compose(pose, step)


def run(log: Path, out: Path, *flags: str) -> dict[str, object]:
    parser = argparse.ArgumentParser()
    slam_cli.add_arguments(parser)
    args = parser.parse_args([str(log), "--out", str(out), "--particles", "4", *flags])
    assert slam_cli.run(args) == 0
    stats: dict[str, object] = json.loads((out / "stats.json").read_text())
    with (out / "trajectory.csv").open() as stream:
        assert len(list(csv.DictReader(stream))) == stats["scans"]  # every scan has a pose
    return stats


@pytest.fixture
def lidar_log(tmp_path: Path) -> Path:
    log = tmp_path / "lidar.jsonl"
    write_log(log, LIDAR, STEP, (2.5, 1.5))
    return log


def test_a_laser_log_gets_the_laser_thresholds(lidar_log: Path, tmp_path: Path) -> None:
    laser = UPDATE_THRESHOLDS["laser"]
    assert laser.turn_rad > STEP.theta * STEPS  # only the travel threshold lets scans through
    stats = run(lidar_log, tmp_path / "out")
    assert stats["linear_update_m"] == laser.travel_m
    assert stats["angular_update_rad"] == laser.turn_rad
    assert stats["scans"] == STEPS and stats["filtered_scans"] == filtered(laser.travel_m) < STEPS


def test_explicit_flags_win_on_a_laser_log(lidar_log: Path, tmp_path: Path) -> None:
    every = run(lidar_log, tmp_path / "every", "--linear-update", "0", "--angular-update", "0")
    assert every["filtered_scans"] == STEPS
    assert (every["linear_update_m"], every["angular_update_rad"]) == (0.0, 0.0)
    tighter = run(lidar_log, tmp_path / "tight", "--linear-update", "0.2")
    assert tighter["linear_update_m"] == 0.2
    assert tighter["angular_update_rad"] == UPDATE_THRESHOLDS["laser"].turn_rad
    assert tighter["filtered_scans"] == filtered(0.2)


def test_an_ir_log_keeps_every_scan_unless_asked(tmp_path: Path) -> None:
    log = tmp_path / "ir.jsonl"
    write_log(log, IR, Pose(0.02, 0.0, 0.05), (0.45, 0.35))
    stats = run(log, tmp_path / "ir")
    assert stats["filtered_scans"] == STEPS
    assert (stats["linear_update_m"], stats["angular_update_rad"]) == (0.0, 0.0)
    asked = run(log, tmp_path / "asked", "--linear-update", "0.1", "--angular-update", "1.0")
    assert asked["filtered_scans"] < STEPS and asked["linear_update_m"] == 0.1


def test_the_breezyslam_log_is_filtered_after_the_laser_thresholds(
    tmp_path: Path, breezy_exp1: Path
) -> None:
    stats = run(breezy_exp1, tmp_path / "exp1", "--max-scans", "120")
    assert stats["scans"] == 120 and stats["linear_update_m"] == UPDATE_THRESHOLDS["laser"].travel_m
    assert stats["filtered_scans"] < 40  # 10 Hz, about 6 cm per scan
