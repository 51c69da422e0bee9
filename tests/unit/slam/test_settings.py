"""Update thresholds per sensor: lasers skip scans the robot has barely moved between, the
EV3's turrets filter every scan, and what the caller asks for wins over both."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.slam import settings as settings_module
from backend.slam.engine import SlamEngine
from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose
from backend.slam.settings import (
    UPDATE_THRESHOLDS,
    SlamSettings,
    UpdateThresholds,
    update_thresholds,
)

IR = SensorGeometry("ir", TURRET_ANGLES_RAD, max_range_m=0.7, noise_sd_m=0.01)
ULTRASONIC = SensorGeometry("ultrasonic", TURRET_ANGLES_RAD, max_range_m=2.6, noise_sd_m=0.02)
LASERS = {
    "carmen": SensorGeometry(
        "carmen-flaser", tuple(np.linspace(-math.pi / 2, math.pi / 2, 180)), 50.0
    ),
    "breezyslam": SensorGeometry(
        "urg-04lx", tuple(np.radians(np.linspace(-120.0, 120.0, 541))), 4.0
    ),
    "simulated lidar": SensorGeometry(
        "lidar", tuple(np.linspace(-math.pi, math.pi, 360, endpoint=False)), 8.0
    ),
}


def test_the_laser_thresholds_are_gmapping_like_and_the_ev3_filters_every_scan() -> None:
    laser, ev3 = UPDATE_THRESHOLDS["laser"], UPDATE_THRESHOLDS["ev3"]
    assert laser.travel_m > 0.1 and laser.turn_rad > 0.1  # GMapping: 1.0 m / 0.5 rad
    assert (ev3.travel_m, ev3.turn_rad) == (0.0, 0.0)
    assert SlamSettings().min_travel_m == 0.0 and SlamSettings().min_turn_rad == 0.0


@pytest.mark.parametrize("name", sorted(LASERS))
def test_a_laser_gets_the_laser_thresholds(name: str) -> None:
    sensor = LASERS[name]
    settings = SlamSettings.for_sensor(sensor)
    laser = UPDATE_THRESHOLDS["laser"]
    assert update_thresholds(sensor) == laser
    assert (settings.min_travel_m, settings.min_turn_rad) == (laser.travel_m, laser.turn_rad)
    assert settings.scan_match_iterations > 0  # and the rest of the laser defaults with them


@pytest.mark.parametrize("sensor", [IR, ULTRASONIC], ids=["ir", "ultrasonic"])
def test_the_ev3_turrets_keep_every_scan(sensor: SensorGeometry) -> None:
    settings = SlamSettings.for_sensor(sensor)
    assert update_thresholds(sensor) == UPDATE_THRESHOLDS["ev3"]
    assert (settings.min_travel_m, settings.min_turn_rad) == (0.0, 0.0)
    assert settings == SlamSettings()


def test_what_the_caller_asks_for_wins() -> None:
    carmen = LASERS["carmen"]
    every = SlamSettings.for_sensor(carmen, min_travel_m=0.0, min_turn_rad=0.0)
    assert (every.min_travel_m, every.min_turn_rad) == (0.0, 0.0)
    one = SlamSettings.for_sensor(carmen, min_travel_m=0.2)  # the other stays the default
    assert (one.min_travel_m, one.min_turn_rad) == (0.2, UPDATE_THRESHOLDS["laser"].turn_rad)
    ir = SlamSettings.for_sensor(IR, min_travel_m=0.1, min_turn_rad=0.3)
    assert (ir.min_travel_m, ir.min_turn_rad) == (0.1, 0.3)


def test_the_choice_is_made_in_one_place(monkeypatch: pytest.MonkeyPatch) -> None:
    """for_sensor reads UPDATE_THRESHOLDS, so changing the table changes every default."""
    table = {**UPDATE_THRESHOLDS, "laser": UpdateThresholds(0.75, 0.6)}
    monkeypatch.setattr(settings_module, "UPDATE_THRESHOLDS", table)
    settings = SlamSettings.for_sensor(LASERS["breezyslam"])
    assert (settings.min_travel_m, settings.min_turn_rad) == (0.75, 0.6)
    assert SlamSettings.for_sensor(IR).min_travel_m == 0.0


def test_a_laser_engine_by_default_filters_only_after_enough_travel() -> None:
    """The default engine of a laser skips scans a few centimetres apart (placed by
    odometry, so every scan still has a pose) and filters the first one past the threshold."""
    sensor = LASERS["simulated lidar"]
    travel = UPDATE_THRESHOLDS["laser"].travel_m
    engine = SlamEngine(sensor, SlamSettings.for_sensor(sensor, particles=3, seed=1))
    ranges = np.full(sensor.beam_count, 2.0)
    step = travel / 4.5  # four steps stay below the threshold, the fifth passes it
    processed = [
        engine.update(Observation(float(k), Pose(k * step, 0.0, 0.0), ranges)).processed
        for k in range(6)
    ]
    assert processed == [True, False, False, False, False, True]
    assert engine.best_trajectory().shape == (6, 4)
    ir_engine = SlamEngine(IR, SlamSettings.for_sensor(IR, particles=3, seed=1))
    short = np.full(IR.beam_count, 0.5)
    assert all(
        ir_engine.update(Observation(float(k), Pose(0.01 * k, 0.0, 0.0), short)).processed
        for k in range(4)
    )
