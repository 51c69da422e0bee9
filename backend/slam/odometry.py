"""Dead reckoning from wheel encoders: the odometry that the motion model takes as input.

The EV3's tacho counts (one count per degree) are the only odometry the robot
has; the student project guessed motion from elapsed time instead. The same
integration serves the simulator's link, the real EV3 link and logs that record
wheel ticks.
"""

from __future__ import annotations

import math

from backend.slam.pose import Pose, wrap_angle


class WheelOdometry:
    """Integrates left/right encoder counts of a differential drive into a pose.

    Each update is integrated as an arc (exact for constant wheel speeds
    between two readings), starting from ``start``.
    """

    def __init__(
        self,
        wheel_diameter_m: float,
        axle_track_m: float,
        counts_per_rev: float = 360.0,
        start: Pose = Pose(0.0, 0.0, 0.0),
    ) -> None:
        if wheel_diameter_m <= 0 or axle_track_m <= 0 or counts_per_rev <= 0:
            raise ValueError(
                "wheel diameter, axle track and counts per revolution must be positive"
            )
        self.metres_per_count = math.pi * wheel_diameter_m / counts_per_rev
        self.axle_track_m = axle_track_m
        self.pose = start
        self._last_counts: tuple[float, float] | None = None

    def update(self, left_count: float, right_count: float) -> Pose:
        """Take the current absolute counts and return the integrated pose."""
        if self._last_counts is None:
            self._last_counts = (left_count, right_count)
            return self.pose
        left_m = (left_count - self._last_counts[0]) * self.metres_per_count
        right_m = (right_count - self._last_counts[1]) * self.metres_per_count
        self._last_counts = (left_count, right_count)
        self.pose = integrate_arc(self.pose, left_m, right_m, self.axle_track_m)
        return self.pose


def integrate_arc(pose: Pose, left_m: float, right_m: float, axle_track_m: float) -> Pose:
    """Move ``pose`` by the wheel travels of a differential drive, along the arc they describe."""
    distance_m = 0.5 * (left_m + right_m)
    turn_rad = (right_m - left_m) / axle_track_m
    if abs(turn_rad) < 1e-9:
        dx = distance_m * math.cos(pose.theta)
        dy = distance_m * math.sin(pose.theta)
    else:
        radius_m = distance_m / turn_rad
        dx = radius_m * (math.sin(pose.theta + turn_rad) - math.sin(pose.theta))
        dy = -radius_m * (math.cos(pose.theta + turn_rad) - math.cos(pose.theta))
    return Pose(pose.x + dx, pose.y + dy, wrap_angle(pose.theta + turn_rad))
