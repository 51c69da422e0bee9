"""Coverage: how much of the floor the robot can reach the map marks known.

One definition for the live service, its ``stats.json`` and the benchmark
(docs/formats.md): the *reachable floor* is every free cell of the world image
whose centre has at least the robot's radius of clearance to the nearest wall
cell (so that the robot's centre fits there; the outside of the image is wall),
4-connected to the start. Coverage is the share of those cells whose centre falls
in a map cell the map classifies, occupied or free (``OccupancyGrid.classes``, as
map.pgm writes them); a cell the map has never placed counts as unknown.

The floor depends only on the world and the robot, so it is computed once per
run; each figure is then one class look-up per floor cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from backend.sim.world import World
from backend.slam.grid_map import OccupancyGrid
from backend.slam.pose import Pose

WORLD_FRAME = Pose(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ReachableFloor:
    """The world cells the robot's centre can reach from the start."""

    mask: np.ndarray  # bool (rows, cols) of the world image, rows-down
    centres_m: np.ndarray  # (K, 2) world (x, y) of the cell centres where ``mask`` is true

    @property
    def cell_count(self) -> int:
        return int(self.centres_m.shape[0])


def reachable_floor(world: World, robot_radius_m: float) -> ReachableFloor:
    """The free cells with at least ``robot_radius_m`` of clearance, 4-connected to the start.

    Clearance is from a cell's centre to the nearest wall cell's edge, as the automatic start
    pose measures it. Should the start's own cell fall short (a start set by hand against a
    wall), the floor is the region of the nearest cell that has room enough.
    """
    free = np.pad(~np.asarray(world.occupied, dtype=bool), 1, constant_values=False)
    clearance_m = (ndimage.distance_transform_edt(free) - 0.5) * world.resolution_m
    roomy = (free & (clearance_m >= robot_radius_m))[1:-1, 1:-1]
    if not roomy.any():
        return ReachableFloor(np.zeros(world.occupied.shape, dtype=bool), np.zeros((0, 2)))
    labels, _ = ndimage.label(roomy)
    row, col = (int(v) for v in world.cell_of(world.start.x, world.start.y))
    inside = 0 <= row < world.rows and 0 <= col < world.cols
    if not (inside and roomy[row, col]):
        rows, cols = np.nonzero(roomy)
        nearest = int(np.argmin((rows - row) ** 2 + (cols - col) ** 2))
        row, col = int(rows[nearest]), int(cols[nearest])
    mask = labels == labels[row, col]
    x, y = world.center_of(*np.nonzero(mask))
    return ReachableFloor(mask, np.column_stack([x, y]).astype(np.float64))


def coverage(floor: ReachableFloor, grid: OccupancyGrid, map_in_world: Pose = WORLD_FRAME) -> float:
    """Share (0 … 1) of the reachable floor that ``grid`` marks known; NaN without a floor.

    ``map_in_world`` is the map frame's pose in the world (world point = map_in_world ⊕ map
    point): the identity for a map built from the world's start pose, the true start pose
    for one built from the origin."""
    if floor.cell_count == 0:
        return math.nan
    c, s = math.cos(map_in_world.theta), math.sin(map_in_world.theta)
    dx = floor.centres_m[:, 0] - map_in_world.x
    dy = floor.centres_m[:, 1] - map_in_world.y
    mx, my = c * dx + s * dy, -s * dx + c * dy
    res = grid.resolution_m
    rows_total, cols_total = grid.shape
    cols = np.floor((mx - grid.origin_xy_m[0]) / res).astype(np.int64)
    rows = rows_total - 1 - np.floor((my - grid.origin_xy_m[1]) / res).astype(np.int64)
    inside = (rows >= 0) & (rows < rows_total) & (cols >= 0) & (cols < cols_total)
    known = np.zeros(floor.cell_count, dtype=bool)
    known[inside] = grid.classes()[rows[inside], cols[inside]] != -1
    return float(known.mean())
