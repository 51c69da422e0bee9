"""Frontiers (Yamauchi 1997): the free cells that border unknown space, grouped into clusters.

A frontier is where driving and scanning can still add to the map; when no
frontier the robot can reach is left, the map is as complete as it can get.
Clusters narrower than the robot are ignored: the robot could not drive into
the space behind them (and on the EV3's sparse scans they are mostly the gaps
between two rays). Each cluster offers a goal: the cell of the cluster nearest
its centroid among those the robot's centre may occupy or, for a frontier the
robot cannot stand on (along a wall, closer than its radius), the free cell
nearest to it within viewing distance: a scan from there still covers it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from backend.explore.grid_view import (
    EIGHT_NEIGHBOURS,
    FOUR_NEIGHBOURS,
    FREE,
    UNKNOWN,
    CellGrid,
)


@dataclass(frozen=True)
class Frontier:
    """One cluster of frontier cells, in grid indices and in map-frame metres."""

    cells: np.ndarray  # (K, 2) int: row, col
    points_m: np.ndarray  # (K, 2): map-frame cell centres
    centroid_m: tuple[float, float]
    goal_m: tuple[float, float] | None  # None: no cell of the cluster is in free_space
    resolution_m: float

    @property
    def size(self) -> int:
        return len(self.cells)

    @property
    def size_m(self) -> float:
        """Length of the frontier in metres, roughly: its cells times the cell size."""
        return self.size * self.resolution_m


def frontier_mask(classes: np.ndarray, adjacency: int = 8) -> np.ndarray:
    """Free cells with an unknown 4- or 8-neighbour (cells off the grid count as unknown)."""
    if adjacency not in (4, 8):
        raise ValueError(f"adjacency must be 4 or 8, not {adjacency}")
    structure = EIGHT_NEIGHBOURS if adjacency == 8 else FOUR_NEIGHBOURS
    unknown = np.pad(classes == UNKNOWN, 1, constant_values=True)
    near_unknown = ndimage.binary_dilation(unknown, structure)[1:-1, 1:-1]
    return (classes == FREE) & near_unknown


def find_frontiers(
    grid: CellGrid,
    *,
    robot_diameter_m: float,
    free_space: np.ndarray | None = None,
    goal_reach_m: float = 0.0,
    adjacency: int = 8,
) -> list[Frontier]:
    """Frontier clusters (8-connected) of at least ``robot_diameter_m / resolution`` cells.

    ``free_space`` (bool, the grid's shape) is where the robot's centre may be, e.g. the
    planner's inflated free cells or the cells a wavefront reached; a cluster's goal is
    its cell nearest its centroid within it. Without it, any frontier cell may be a goal.
    A cluster with no cell in ``free_space`` gets the ``free_space`` cell nearest to it if
    that is at most ``goal_reach_m`` away, else no goal.
    """
    mask = frontier_mask(grid.classes, adjacency)
    labels, count = ndimage.label(mask, EIGHT_NEIGHBOURS)
    if count == 0:
        return []
    min_cells = robot_diameter_m / grid.resolution_m
    allowed = free_space if free_space is not None else np.ones(grid.shape, dtype=bool)
    nearest_allowed: tuple[np.ndarray, np.ndarray] | None = None
    if goal_reach_m > 0.0 and allowed.any():
        distance, indices = ndimage.distance_transform_edt(~allowed, return_indices=True)
        nearest_allowed = (distance * grid.resolution_m, indices)
    order = np.argsort(labels.ravel(), kind="stable")
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    bounds = np.cumsum(sizes)
    frontiers = []
    for label in range(1, count + 1):
        if sizes[label] < min_cells:
            continue
        flat = order[bounds[label - 1] : bounds[label]]
        rows, cols = np.unravel_index(flat, grid.shape)
        points = grid.centres_m(rows, cols)
        centroid = points.mean(axis=0)
        usable = allowed[rows, cols]
        goal: tuple[float, float] | None = None
        if usable.any():
            candidates = points[usable]
            nearest = int(np.argmin(np.hypot(*(candidates - centroid).T)))
            goal = (float(candidates[nearest, 0]), float(candidates[nearest, 1]))
        elif nearest_allowed is not None:
            distance_m, indices = nearest_allowed
            closest = int(np.argmin(distance_m[rows, cols]))
            r, c = int(rows[closest]), int(cols[closest])
            if distance_m[r, c] <= goal_reach_m:
                goal = grid.centre_m(int(indices[0][r, c]), int(indices[1][r, c]))
        frontiers.append(
            Frontier(
                cells=np.stack([rows, cols], axis=1),
                points_m=points,
                centroid_m=(float(centroid[0]), float(centroid[1])),
                goal_m=goal,
                resolution_m=grid.resolution_m,
            )
        )
    return frontiers
