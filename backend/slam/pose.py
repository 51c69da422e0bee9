"""Planar poses (x, y, theta) in metres and radians, REP 103 frames.

The small pieces of SE(2) algebra that the motion model, the simulator and
odometry all share live here so that there is one definition of each.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Pose(NamedTuple):
    """A pose in the plane: position in metres, heading in radians counter-clockwise from +x."""

    x: float
    y: float
    theta: float


def wrap_angle(angle_rad: float) -> float:
    """Return the angle folded into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def wrap_angles(angles_rad: np.ndarray) -> np.ndarray:
    """:func:`wrap_angle` for an array: every angle folded into [-pi, pi)."""
    return np.mod(angles_rad + np.pi, 2.0 * np.pi) - np.pi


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


def compose_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`compose` for arrays of poses ``(..., 3)`` (rows broadcast against each other)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    theta = wrap_angles(a[..., 2] + b[..., 2])
    return np.stack([x, y, theta], axis=-1)


def relative_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`relative` for arrays of poses ``(..., 3)`` (rows broadcast against each other)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    theta = wrap_angles(b[..., 2] - a[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, theta], axis=-1)
