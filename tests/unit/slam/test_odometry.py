import math

import pytest

from backend.slam.odometry import WheelOdometry, integrate_arc
from backend.slam.pose import Pose

WHEEL_DIAMETER_M = 0.056
AXLE_TRACK_M = 0.12


def counts_for(distance_m: float) -> float:
    return distance_m / (math.pi * WHEEL_DIAMETER_M) * 360.0


def test_first_update_sets_the_reference_without_moving() -> None:
    odometry = WheelOdometry(WHEEL_DIAMETER_M, AXLE_TRACK_M)
    assert odometry.update(1234, -56) == Pose(0.0, 0.0, 0.0)


def test_equal_counts_drive_straight_along_heading() -> None:
    odometry = WheelOdometry(WHEEL_DIAMETER_M, AXLE_TRACK_M, start=Pose(1.0, 1.0, math.pi / 2))
    odometry.update(0, 0)
    pose = odometry.update(counts_for(0.5), counts_for(0.5))
    assert pose.x == pytest.approx(1.0)
    assert pose.y == pytest.approx(1.5)
    assert pose.theta == pytest.approx(math.pi / 2)


def test_opposite_counts_turn_on_the_spot() -> None:
    odometry = WheelOdometry(WHEEL_DIAMETER_M, AXLE_TRACK_M)
    odometry.update(0, 0)
    wheel_arc_m = (math.pi / 2) * AXLE_TRACK_M / 2  # each wheel's travel for a quarter turn
    pose = odometry.update(-counts_for(wheel_arc_m), counts_for(wheel_arc_m))
    assert pose.x == pytest.approx(0.0, abs=1e-12)
    assert pose.y == pytest.approx(0.0, abs=1e-12)
    assert pose.theta == pytest.approx(math.pi / 2)


def test_arc_of_a_quarter_circle_ends_where_geometry_says() -> None:
    radius_m = 0.5
    turn_rad = math.pi / 2
    left_m = (radius_m - AXLE_TRACK_M / 2) * turn_rad
    right_m = (radius_m + AXLE_TRACK_M / 2) * turn_rad
    pose = integrate_arc(Pose(0.0, 0.0, 0.0), left_m, right_m, AXLE_TRACK_M)
    assert pose.x == pytest.approx(radius_m)
    assert pose.y == pytest.approx(radius_m)
    assert pose.theta == pytest.approx(turn_rad)


def test_many_small_updates_match_one_big_one() -> None:
    one = WheelOdometry(WHEEL_DIAMETER_M, AXLE_TRACK_M)
    many = WheelOdometry(WHEEL_DIAMETER_M, AXLE_TRACK_M)
    one.update(0, 0)
    many.update(0, 0)
    for i in range(1, 101):
        many.update(3.0 * i, 5.0 * i)
    final = one.update(300.0, 500.0)
    assert many.pose == pytest.approx(final)


def test_rejects_nonsense_geometry() -> None:
    with pytest.raises(ValueError, match="positive"):
        WheelOdometry(0.0, AXLE_TRACK_M)
