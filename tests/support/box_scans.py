"""Exact scans inside a box centred on the origin, for tests that need a log of a robot in a
room without running the simulator (import as ``tests.support.box_scans``)."""

from __future__ import annotations

import math

import numpy as np

from backend.slam.geometry import SensorGeometry
from backend.slam.pose import Pose


def box_ranges(sensor: SensorGeometry, pose: Pose, half_x: float, half_y: float) -> np.ndarray:
    """The range along each beam from ``pose`` to the box's walls (rounded to 0.1 mm), NaN
    beyond the sensor's range."""
    out = np.full(sensor.beam_count, np.nan)
    for i, a in enumerate(sensor.beam_angles_rad):
        c, s = math.cos(pose.theta + a), math.sin(pose.theta + a)
        hits = []
        if abs(c) > 1e-12:
            hits += [(half_x - pose.x) / c, (-half_x - pose.x) / c]
        if abs(s) > 1e-12:
            hits += [(half_y - pose.y) / s, (-half_y - pose.y) / s]
        r = min(h for h in hits if h > 0)
        if r < sensor.max_range_m:
            out[i] = round(r, 4)
    return out
