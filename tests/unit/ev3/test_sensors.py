"""The EV3's sensors as the hardware has them: the IR calibration curve, range limits, geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.ev3 import sensors
from backend.ev3.sensors import (
    IR_RANGE_M,
    ULTRASONIC_MAX_RANGE_M,
    ULTRASONIC_MIN_RANGE_M,
    distance_from_proximity,
    ev3_sensor_geometry,
    proximity_from_distance,
)
from backend.slam.geometry import TURRET_ANGLES_RAD

# --- IR calibration curve ----------------------------------------------------------------------


def test_ir_curve_end_points_and_shape() -> None:
    assert float(proximity_from_distance(0.0)) == 0.0
    assert float(proximity_from_distance(IR_RANGE_M)) == pytest.approx(100.0)
    assert float(proximity_from_distance(2.0)) == 100.0
    assert float(proximity_from_distance(np.inf)) == 100.0
    # p = 100 * (d / 0.7) ** 0.7: at 35 cm, 100 * 0.5 ** 0.7 = 61.56, not the linear 50.
    assert float(proximity_from_distance(0.35)) == pytest.approx(61.5572, abs=1e-3)


def test_ir_curve_is_monotone_and_invertible() -> None:
    d = np.linspace(0.0, 0.69, 500)
    p = proximity_from_distance(d)
    assert np.all(np.diff(p) > 0)
    assert np.all((p >= 0) & (p <= 100))
    np.testing.assert_allclose(distance_from_proximity(p), d, atol=1e-12)
    readings = np.arange(0, 100)
    distances = distance_from_proximity(readings)
    assert np.all(np.diff(distances) > 0)
    np.testing.assert_allclose(proximity_from_distance(distances), readings, atol=1e-9)


def test_ir_full_scale_reading_means_no_return() -> None:
    assert np.isnan(distance_from_proximity(100))
    assert np.isnan(distance_from_proximity(np.nan))
    assert float(distance_from_proximity(-3)) == 0.0


def test_curve_constants_are_public_for_the_real_ev3_link() -> None:
    for name in ("IR_RANGE_M", "IR_CURVE_EXPONENT", "IR_PROXIMITY_MAX"):
        assert hasattr(sensors, name)


# --- geometry ------------------------------------------------------------------------------------


def test_the_geometry_of_each_sensor_an_agent_can_announce() -> None:
    ir = ev3_sensor_geometry("ir", TURRET_ANGLES_RAD)
    assert ir.kind == "ir" and ir.beam_count == 36
    assert ir.max_range_m == IR_RANGE_M and ir.min_range_m == 0.0
    angles = (0.0, math.pi / 2)
    ultrasonic = ev3_sensor_geometry("ultrasonic", angles)
    assert ultrasonic.kind == "ultrasonic" and ultrasonic.beam_angles_rad == angles
    assert ultrasonic.min_range_m == ULTRASONIC_MIN_RANGE_M
    assert ultrasonic.max_range_m == ULTRASONIC_MAX_RANGE_M
    with pytest.raises(ValueError, match="lidar"):
        ev3_sensor_geometry("lidar", angles)
