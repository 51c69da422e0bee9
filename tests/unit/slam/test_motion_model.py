"""The odometry motion model: decomposition and sample statistics against the analytic values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.slam.motion_model import OdometryDelta, OdometryMotionModel, decompose
from backend.slam.pose import Pose, compose, wrap_angles


def test_decompose_recovers_rotation_translation_rotation() -> None:
    a = Pose(1.0, 2.0, 0.3)
    b = compose(compose(a, Pose(0.0, 0.0, 0.2)), Pose(0.5, 0.0, -0.4))
    d = decompose(a, b)
    assert d.rot1 == pytest.approx(0.2)
    assert d.trans == pytest.approx(0.5)
    assert d.rot2 == pytest.approx(-0.4)


def test_backwards_motion_is_a_negative_translation_not_a_half_turn() -> None:
    a = Pose(0.0, 0.0, 0.0)
    d = decompose(a, Pose(-0.3, 0.0, 0.0))
    assert d == OdometryDelta(pytest.approx(0.0), pytest.approx(-0.3), pytest.approx(0.0))  # type: ignore[arg-type]


def test_turn_in_place_is_all_rot2() -> None:
    d = decompose(Pose(0.0, 0.0, 3.0), Pose(0.0, 0.0, -3.0))
    assert d.trans == 0.0 and d.rot1 == 0.0
    assert d.rot2 == pytest.approx(2 * math.pi - 6.0)


def test_sample_mean_and_spread_match_the_analytic_variances() -> None:
    model = OdometryMotionModel(0.04, 0.01, 0.0025, 0.0009)
    delta = OdometryDelta(rot1=0.3, trans=0.5, rot2=-0.2)
    var_r1, var_t, var_r2 = model.variances(delta)
    assert var_r1 == pytest.approx(0.04 * 0.09 + 0.01 * 0.25)
    assert var_t == pytest.approx(0.0025 * 0.25 + 0.0009 * (0.09 + 0.04))
    assert var_r2 == pytest.approx(0.04 * 0.04 + 0.01 * 0.25)
    n = 200_000
    start = np.tile([1.0, -1.0, 0.5], (n, 1))
    moved = model.sample(start, delta, np.random.default_rng(3))
    # Recover each sample's (rot1, trans, rot2) from its end pose.
    dx, dy = moved[:, 0] - 1.0, moved[:, 1] + 1.0
    trans = np.hypot(dx, dy)
    rot1 = np.arctan2(dy, dx) - 0.5
    rot2 = wrap_angles(moved[:, 2] - 0.5 - rot1)
    for samples, mean, var in ((rot1, 0.3, var_r1), (trans, 0.5, var_t), (rot2, -0.2, var_r2)):
        se = math.sqrt(var / n)
        assert abs(samples.mean() - mean) < 5 * se
        assert samples.var() == pytest.approx(var, rel=0.02)
    # The end position's mean lies where the noise-free motion ends, up to second-order shrinkage.
    exact = compose(Pose(1.0, -1.0, 0.5), Pose(0.0, 0.0, 0.3))
    exact = compose(exact, Pose(0.5, 0.0, -0.2))
    assert moved[:, 0].mean() == pytest.approx(exact.x, abs=0.01)
    assert moved[:, 1].mean() == pytest.approx(exact.y, abs=0.01)


def test_no_noise_means_exact_motion_and_angles_stay_wrapped() -> None:
    model = OdometryMotionModel(0.0, 0.0, 0.0, 0.0)
    poses = np.array([[0.0, 0.0, 3.1], [1.0, 1.0, -3.1]])
    moved = model.sample(poses, OdometryDelta(0.0, 1.0, 0.2), np.random.default_rng(0))
    np.testing.assert_allclose(
        moved[:, :2], [[math.cos(3.1), math.sin(3.1)], [1 + math.cos(-3.1), 1 + math.sin(-3.1)]]
    )
    assert (moved[:, 2] >= -math.pi).all() and (moved[:, 2] < math.pi).all()
    assert moved[0, 2] == pytest.approx(3.3 - 2 * math.pi)


def test_covariance_matches_the_spread_of_samples_in_the_start_frame() -> None:
    """The pose graph's odometry edges use the first-order covariance; with small noise it must
    agree with the samples' covariance of (x, y, theta) relative to the start pose."""
    model = OdometryMotionModel(0.02**2, 0.03**2, 0.02**2, 0.001**2)
    delta = OdometryDelta(rot1=0.4, trans=0.3, rot2=-0.9)
    n = 200_000
    moved = model.sample(np.zeros((n, 3)), delta, np.random.default_rng(5))
    sampled = np.cov(moved.T)
    np.testing.assert_allclose(model.covariance(delta), sampled, rtol=0.05, atol=1e-7)
