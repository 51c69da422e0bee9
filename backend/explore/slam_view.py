"""What a policy sees of the SLAM estimate beside each observation.

A planner needs to know where the robot stands on the map, how sure the filter is of
it, and the map itself; a reactive policy (the wall follower, teleop) needs none of it.
The dense map costs O(map) to build, so it is built only when a policy asks for it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from backend.slam.engine import SlamEngine, SlamEstimate
from backend.slam.grid_map import OccupancyGrid
from backend.slam.pose import Pose


@dataclass(frozen=True, eq=False)
class SlamView:
    """The estimate after the observation was taken in; poses in the SLAM map frame."""

    best_pose: Pose  # the best particle's pose
    covariance: np.ndarray  # (3, 3) of the particles' x, y, theta (theta wrapped around the mean)
    # The best particle's live map as it stands when called (O(map): call it once, this step).
    live_map: Callable[[], OccupancyGrid]

    @property
    def spread_m(self) -> float:
        """How far the particles lie from their mean position, RMS (m)."""
        return math.sqrt(max(0.0, float(self.covariance[0, 0] + self.covariance[1, 1])))

    @classmethod
    def of(cls, engine: SlamEngine, estimate: SlamEstimate) -> SlamView:
        """The view of ``estimate``, the engine's latest update."""
        return cls(
            best_pose=estimate.best_pose,
            covariance=estimate.covariance,
            live_map=lambda: engine.best_map(rebuild=False),
        )
