import math

import numpy as np
import pytest

from backend.explore.scan_view import ScanView
from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose

IR = SensorGeometry(kind="ir", beam_angles_rad=TURRET_ANGLES_RAD, max_range_m=0.7)


def view(ranges: dict[int, float]) -> ScanView:
    values = np.full(36, np.nan)
    for bearing_deg, range_m in ranges.items():
        values[(bearing_deg // 10) % 36] = range_m
    return ScanView(IR, Observation(t=0.0, odom=Pose(0, 0, 0), ranges_m=values))


def test_bearings_are_folded_so_that_right_is_negative() -> None:
    scan = view({270: 0.3})
    mask = scan.window(-95, -85)
    assert np.count_nonzero(mask) == 1
    assert scan.side_distances_m(-95, -85) == pytest.approx([0.3])


def test_nearest_return_and_none_for_an_empty_scan() -> None:
    assert view({40: 0.5, 120: 0.2}).nearest() == pytest.approx((math.radians(120), 0.2))
    assert view({}).nearest() is None


def test_front_clearance_counts_only_returns_in_the_robot_corridor() -> None:
    # 0.3 m at 30 degrees is 0.15 m to the side: outside a 0.08 m half-width corridor.
    assert view({30: 0.3}).front_clearance_m(0.08) == math.inf
    assert view({30: 0.3, 0: 0.5}).front_clearance_m(0.08) == pytest.approx(0.5)
    assert view({10: 0.4}).front_clearance_m(0.08) == pytest.approx(
        0.4 * math.cos(math.radians(10))
    )


def test_wall_angle_of_a_wall_that_closes_in_ahead() -> None:
    # A wall on the right, at 20 degrees to the heading, passing 0.2 m to the right of the robot.
    slope = math.tan(math.radians(20))
    ranges = {}
    for bearing_deg in range(-140, -30, 10):
        b = math.radians(bearing_deg)
        # Intersect the ray (r cos b, r sin b) with the line y = -0.2 + slope * x.
        r = -0.2 / (math.sin(b) - slope * math.cos(b))
        if 0 < r < 0.7:
            ranges[bearing_deg] = r
    angle = view(ranges).wall_angle_rad(-140, -40, max_distance_m=0.7)
    assert angle == pytest.approx(math.radians(20), abs=1e-6)
