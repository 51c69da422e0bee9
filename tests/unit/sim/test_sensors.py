"""Sensor models: noise statistics, cones, range limits, the factory (the IR curve: tests/unit/ev3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.ev3.sensors import proximity_from_distance
from backend.sim.sensors import (
    InfraredProximitySensor,
    Lidar,
    TurretTiming,
    UltrasonicSensor,
    make_sensor,
)
from backend.slam.geometry import TURRET_ANGLES_RAD


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


# --- IR sensor model ---------------------------------------------------------------------------


def test_ir_readings_are_integers_in_range_and_nan_beyond_range() -> None:
    sensor = InfraredProximitySensor(outlier_probability=0.0)
    true = np.array([0.0, 0.05, 0.3, 0.6, 0.9, np.inf, np.nan])
    raw = sensor.read_proximity(np.tile(true, 200), rng())
    assert raw.dtype.kind == "i"
    assert raw.min() >= 0 and raw.max() <= 100
    raw = raw.reshape(200, -1)
    assert np.all(raw[:, 4:] == 100)  # 0.9 m, inf and NaN: nothing in range
    ranges = sensor.measure(np.tile(true, 200), rng()).reshape(200, -1)
    assert np.all(np.isnan(ranges[:, 4:]))
    assert not np.any(np.isnan(ranges[:, :3]))
    # Quantised: every returned range is the distance of a whole proximity value.
    finite = ranges[np.isfinite(ranges)]
    p = proximity_from_distance(finite)
    np.testing.assert_allclose(p, np.rint(p), atol=1e-9)


def test_ir_noise_statistics() -> None:
    sensor = InfraredProximitySensor(outlier_probability=0.0)
    n = 20_000
    for true_m in (0.1, 0.5):
        raw = sensor.read_proximity(np.full(n, true_m), rng(3)).astype(float)
        clean = float(proximity_from_distance(true_m))
        expected_sd = 1.0 + (2.0 - 1.0) * clean / 100.0  # 1 unit near, 2 units at full range
        assert abs(raw.mean() - clean) < 0.05
        # Rounding to integers adds a variance of 1/12.
        assert raw.std() == pytest.approx(math.sqrt(expected_sd**2 + 1 / 12), rel=0.03)


def test_ir_outliers() -> None:
    sensor = InfraredProximitySensor(noise_near_units=0.0, noise_far_units=0.0)
    n = 50_000
    true_m = 0.3
    raw = sensor.read_proximity(np.full(n, true_m), rng(5))
    clean = int(np.rint(proximity_from_distance(true_m)))
    wrong = np.mean(raw != clean)
    # 1.5 % outliers, of which 100/101 land on a different value.
    assert wrong == pytest.approx(0.015 * 100 / 101, abs=0.002)


def test_ir_geometry_and_scan_duration() -> None:
    sensor = InfraredProximitySensor()
    geometry = sensor.geometry
    assert geometry.kind == "ir"
    assert geometry.beam_count == 36
    assert geometry.beam_angles_rad == TURRET_ANGLES_RAD
    assert geometry.max_range_m == pytest.approx(0.70)
    # 36 readings * 0.05 s settle + 350 deg at 180 deg/s + 350 deg back at 360 deg/s.
    assert sensor.scan_duration_s == pytest.approx(36 * 0.05 + 350 / 180 + 350 / 360)
    slow = InfraredProximitySensor(turret=TurretTiming(settle_s=0.2))
    assert slow.scan_duration_s == pytest.approx(36 * 0.2 + 350 / 180 + 350 / 360)


# --- ultrasonic ---------------------------------------------------------------------------------


def test_ultrasonic_casts_a_cone_per_beam() -> None:
    sensor = UltrasonicSensor(beam_angles_rad=(0.0, math.pi / 2), sub_rays=7)
    angles = sensor.ray_angles_rad
    assert angles.shape == (14,)
    np.testing.assert_allclose(angles[:7], np.radians([-15, -10, -5, 0, 5, 10, 15]))
    np.testing.assert_allclose(angles[7:], math.pi / 2 + np.radians([-15, -10, -5, 0, 5, 10, 15]))


def test_ultrasonic_reports_the_nearest_echo_in_its_cone() -> None:
    sensor = UltrasonicSensor(
        beam_angles_rad=(0.0, 1.0), sub_rays=3, noise_sd_m=0.0, dropout_probability=0.0
    )
    true = np.array([1.2, 0.8, np.inf, np.inf, np.inf, 0.423])
    np.testing.assert_allclose(sensor.measure(true, rng()), [0.8, 0.42])


def test_ultrasonic_range_limits_and_centimetres() -> None:
    sensor = UltrasonicSensor(
        beam_angles_rad=(0.0,) * 5, sub_rays=1, noise_sd_m=0.0, dropout_probability=0.0
    )
    out = sensor.measure(np.array([0.01, 0.05, 1.2345, 2.55, 2.6]), rng())
    np.testing.assert_allclose(out[:4], [0.05, 0.05, 1.23, 2.55])
    assert np.isnan(out[4])
    assert sensor.geometry.min_range_m == 0.05 and sensor.geometry.max_range_m == 2.55


def test_ultrasonic_noise_and_dropouts() -> None:
    sensor = UltrasonicSensor(beam_angles_rad=(0.0,) * 20_000, sub_rays=1)
    out = sensor.measure(np.full(20_000, 1.0), rng(7))
    lost = np.isnan(out)
    assert lost.mean() == pytest.approx(0.01, abs=0.003)
    assert np.nanmean(out) == pytest.approx(1.0, abs=0.001)
    assert np.nanstd(out) == pytest.approx(math.sqrt(0.01**2 + 0.01**2 / 12), rel=0.05)


# --- lidar ---------------------------------------------------------------------------------------


def test_lidar_beams() -> None:
    lidar = Lidar()
    assert lidar.geometry.beam_count == 360
    assert lidar.geometry.max_range_m == 8.0
    assert lidar.scan_duration_s == pytest.approx(0.1)
    np.testing.assert_allclose(lidar.ray_angles_rad[:3], np.radians([0.0, 1.0, 2.0]))
    front = Lidar(beam_count=5, fov_rad=math.pi)
    np.testing.assert_allclose(front.ray_angles_rad, np.linspace(-math.pi / 2, math.pi / 2, 5))
    assert len(Lidar(beam_count=1081, max_range_m=30.0).beam_angles_rad) == 1081


def test_lidar_noise_and_range() -> None:
    lidar = Lidar(beam_count=4, max_range_m=8.0, noise_sd_m=0.0, min_range_m=0.1)
    out = lidar.measure(np.array([2.5, np.inf, 8.5, 0.05]), rng())
    assert out[0] == 2.5
    assert np.all(np.isnan(out[1:]))
    noisy = Lidar(beam_count=10_000, noise_sd_m=0.02)
    out = noisy.measure(np.full(10_000, 3.0), rng(2))
    assert out.mean() == pytest.approx(3.0, abs=0.002)
    assert out.std() == pytest.approx(0.02, rel=0.05)


def test_lidar_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError):
        Lidar(beam_count=0)
    with pytest.raises(ValueError):
        Lidar(max_range_m=-1.0)
    with pytest.raises(ValueError):
        Lidar(fov_rad=7.0)


# --- factory -------------------------------------------------------------------------------------


def test_make_sensor_by_name() -> None:
    assert isinstance(make_sensor("ir"), InfraredProximitySensor)
    assert isinstance(make_sensor("ultrasonic"), UltrasonicSensor)
    lidar = make_sensor("lidar", beam_count=90, max_range_m=4.0)
    assert isinstance(lidar, Lidar)
    assert lidar.geometry.beam_count == 90 and lidar.geometry.max_range_m == 4.0


def test_make_sensor_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown sensor kind 'sonar'.*ir, lidar, ultrasonic"):
        make_sensor("sonar")
    with pytest.raises(ValueError, match="bad options for the 'lidar' sensor"):
        make_sensor("lidar", beams=10)


def test_same_generator_state_gives_same_readings() -> None:
    true = np.linspace(0.05, 0.9, 36)
    for sensor in (InfraredProximitySensor(), UltrasonicSensor(sub_rays=1), Lidar(beam_count=36)):
        a = sensor.measure(true, rng(11))
        b = sensor.measure(true, rng(11))
        c = sensor.measure(true, rng(12))
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c, equal_nan=True)
