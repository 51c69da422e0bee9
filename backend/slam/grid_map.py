"""A dense snapshot of one map with its trajectory: what exports and benchmarks read.

Images are rows-down (row 0 is the top, the largest y), the map frame is y-up;
``origin_xy_m`` is the map-frame position of the lower-left corner of the
lower-left cell, as ROS map_server's ``origin`` means it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from backend.slam.occupancy_mapping import probability


@dataclass(frozen=True)
class OccupancyGrid:
    """Log-odds of a rectangle of cells, rows-down, with the path that built it.

    ``trajectory`` has one row ``(t, x, y, theta)`` per update call, in the map frame.
    """

    log_odds: np.ndarray  # float32 (rows, cols), rows-down
    origin_xy_m: tuple[float, float]
    resolution_m: float
    occupied_log_odds: float
    free_log_odds: float
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def to_grid(self) -> tuple[np.ndarray, tuple[float, float], float]:
        """``(log_odds rows-down, origin_xy_m, resolution_m)``."""
        return self.log_odds, self.origin_xy_m, self.resolution_m

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.log_odds.shape[0]), int(self.log_odds.shape[1])

    def probability(self) -> np.ndarray:
        """p(occupied) per cell, rows-down; 0.5 where nothing was observed."""
        return probability(self.log_odds)

    def classes(self) -> np.ndarray:
        """int8 per cell, rows-down: 1 occupied, 0 free, -1 unknown (thresholds of the mapper)."""
        out = np.full(self.log_odds.shape, -1, dtype=np.int8)
        out[self.log_odds <= self.free_log_odds] = 0
        out[self.log_odds >= self.occupied_log_odds] = 1
        return out

    def cell_centres_m(self, mask: np.ndarray) -> np.ndarray:
        """Map-frame (x, y) centres ``(K, 2)`` of the cells where ``mask`` (rows-down) is true."""
        rows, cols = np.nonzero(mask)
        x = self.origin_xy_m[0] + (cols + 0.5) * self.resolution_m
        y = self.origin_xy_m[1] + (self.shape[0] - 1 - rows + 0.5) * self.resolution_m
        return np.stack([x, y], axis=1)

    def occupied_points_m(self) -> np.ndarray:
        return self.cell_centres_m(self.classes() == 1)

    def free_points_m(self) -> np.ndarray:
        return self.cell_centres_m(self.classes() == 0)
