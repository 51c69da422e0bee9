import math

import numpy as np
import pytest

from backend.slam.pose import (
    Pose,
    compose,
    compose_rows,
    relative,
    relative_rows,
    wrap_angle,
    wrap_angles,
)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (math.pi / 2, math.pi / 2),
        (3 * math.pi / 2, -math.pi / 2),
        (-3 * math.pi, -math.pi),
    ],
)
def test_wrap_angle_folds_into_half_open_interval(angle: float, expected: float) -> None:
    assert wrap_angle(angle) == pytest.approx(expected)


def test_wrap_angles_folds_every_angle_as_wrap_angle_does() -> None:
    angles = np.array([0.0, math.pi / 2, 3 * math.pi / 2, -3 * math.pi, math.pi, 7.5, -0.1])
    wrapped = wrap_angles(angles)
    assert wrapped.shape == angles.shape
    assert ((wrapped >= -math.pi) & (wrapped < math.pi)).all()
    np.testing.assert_allclose(wrapped, [wrap_angle(float(a)) for a in angles], atol=1e-12)
    np.testing.assert_allclose(
        wrapped[[1, 2, 3, 4]], [math.pi / 2, -math.pi / 2, -math.pi, -math.pi]
    )


def test_compose_moves_forward_along_heading() -> None:
    robot = Pose(1.0, 2.0, math.pi / 2)
    ahead = compose(robot, Pose(0.5, 0.0, 0.0))
    assert ahead.x == pytest.approx(1.0)
    assert ahead.y == pytest.approx(2.5)
    assert ahead.theta == pytest.approx(math.pi / 2)


def test_relative_inverts_compose() -> None:
    a = Pose(0.3, -1.2, 2.5)
    b = Pose(-0.7, 0.4, -2.9)
    back = compose(a, relative(a, b))
    assert back.x == pytest.approx(b.x)
    assert back.y == pytest.approx(b.y)
    assert wrap_angle(back.theta - b.theta) == pytest.approx(0.0)
    assert relative(a, a) == pytest.approx(Pose(0.0, 0.0, 0.0))


def test_row_versions_agree_with_the_scalar_ones() -> None:
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    for i in range(5):
        pa, pb = Pose(*a[i]), Pose(*b[i])
        np.testing.assert_allclose(compose_rows(a, b)[i], tuple(compose(pa, pb)), atol=1e-12)
        np.testing.assert_allclose(relative_rows(a, b)[i], tuple(relative(pa, pb)), atol=1e-12)
    np.testing.assert_allclose(relative_rows(a[0], b)[3], tuple(relative(Pose(*a[0]), Pose(*b[3]))))
