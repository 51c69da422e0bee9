"""Reading a scan by direction: what a policy needs to know about the space around the robot."""

from __future__ import annotations

import math

import numpy as np

from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation


class ScanView:
    """A scan's endpoints in the robot frame, with queries by bearing."""

    def __init__(self, sensor: SensorGeometry, observation: Observation) -> None:
        self.bearings_rad = np.angle(
            np.exp(1j * np.asarray(sensor.beam_angles_rad))
        )  # in (-pi, pi]
        self.ranges_m = np.asarray(observation.ranges_m, dtype=np.float64)
        self.max_range_m = sensor.max_range_m
        hit = np.isfinite(self.ranges_m)
        self.hit = hit
        self.x_m = np.where(
            hit, self.ranges_m * np.cos(self.bearings_rad) + sensor.offset_m[0], np.nan
        )
        self.y_m = np.where(
            hit, self.ranges_m * np.sin(self.bearings_rad) + sensor.offset_m[1], np.nan
        )

    def window(self, from_deg: float, to_deg: float) -> np.ndarray:
        """Boolean mask of beams whose bearing lies in [from_deg, to_deg] (robot frame)."""
        lo, hi = math.radians(from_deg), math.radians(to_deg)
        return (self.bearings_rad >= lo - 1e-9) & (self.bearings_rad <= hi + 1e-9)

    def nearest(self) -> tuple[float, float] | None:
        """(bearing, range) of the closest return, or None if the scan saw nothing."""
        if not self.hit.any():
            return None
        index = int(np.nanargmin(self.ranges_m))
        return float(self.bearings_rad[index]), float(self.ranges_m[index])

    def front_clearance_m(self, half_width_m: float) -> float:
        """Distance ahead to the nearest return inside a corridor as wide as the robot; inf if none."""
        ahead = self.hit & (self.x_m > 0) & (np.abs(self.y_m) <= half_width_m)
        return float(np.min(self.x_m[ahead])) if ahead.any() else math.inf

    def side_distances_m(self, from_deg: float, to_deg: float) -> np.ndarray:
        """Perpendicular distances |y| of the returns in a bearing window; NaN where nothing returned."""
        mask = self.window(from_deg, to_deg)
        return np.where(self.hit[mask], np.abs(self.y_m[mask]), np.nan)

    def wall_angle_rad(self, from_deg: float, to_deg: float, max_distance_m: float) -> float | None:
        """Direction of a straight wall fitted to the returns in a window (None if too few points)."""
        mask = self.window(from_deg, to_deg) & self.hit & (self.ranges_m <= max_distance_m)
        if np.count_nonzero(mask) < 3:
            return None
        points = np.stack([self.x_m[mask], self.y_m[mask]], axis=1)
        centred = points - points.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        dx, dy = vt[0]
        if dx < 0:
            dx, dy = -dx, -dy
        return float(math.atan2(dy, dx))
