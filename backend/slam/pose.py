"""Planar poses (x, y, theta) in metres and radians, REP 103 frames.

The small pieces of SE(2) algebra that the motion model, the simulator and
odometry all share live here so that there is one definition of each.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class Pose(NamedTuple):
    """A pose in the plane: position in metres, heading in radians counter-clockwise from +x."""

    x: float
    y: float
    theta: float


def wrap_angle(angle_rad: float) -> float:
    """Return the angle folded into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def compose(a: Pose, b: Pose) -> Pose:
    """Return a ⊕ b: the pose b, given in a's frame, expressed in a's parent frame."""
    cos_a, sin_a = math.cos(a.theta), math.sin(a.theta)
    return Pose(
        a.x + cos_a * b.x - sin_a * b.y,
        a.y + sin_a * b.x + cos_a * b.y,
        wrap_angle(a.theta + b.theta),
    )


def relative(a: Pose, b: Pose) -> Pose:
    """Return a ⊖ b: the pose b expressed in a's frame, so that compose(a, relative(a, b)) == b."""
    cos_a, sin_a = math.cos(a.theta), math.sin(a.theta)
    dx, dy = b.x - a.x, b.y - a.y
    return Pose(cos_a * dx + sin_a * dy, -sin_a * dx + cos_a * dy, wrap_angle(b.theta - a.theta))
