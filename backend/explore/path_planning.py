"""Grid path planning for a disc robot: a Dijkstra wavefront on the inflated occupancy grid.

Walls are inflated by the robot's radius plus a margin with a distance
transform, so the robot can be treated as a point; cells near walls cost more
(a term falling with the distance to the nearest wall), so paths keep to the
middle of a corridor when there is room. One wavefront from the robot gives
the cost to every cell at once: the explorer reads the cost of every frontier
from it and extracts a path only to the one it chooses. Paths are simplified
into straight segments whose every cell is free in the inflated grid.

Unknown cells are blocked by default (a path stays on cells the robot has
seen); with ``unknown_cost`` they may be crossed at that factor of the cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from backend.explore.grid_view import OCCUPIED, UNKNOWN, CellGrid

# Half of the 8-neighbourhood: each undirected edge once (right, down, down-right, down-left).
_EDGE_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))
_SIMPLIFY_SAMPLES_PER_CELL = 4
# How far beyond the inflated wall a cell still costs more (paths keep to the middle).
DEFAULT_WALL_COST_RANGE_M = 0.15


@dataclass(frozen=True)
class Path:
    """Map-frame waypoints from the start to the goal: straight segments, corners only."""

    waypoints_m: np.ndarray  # (K, 2), K >= 1; the first is the start, the last the goal
    length_m: float
    cost: float  # wavefront cost of the goal: length weighted by nearness to walls


def wall_clearance_m(grid: CellGrid) -> np.ndarray:
    """Per cell, a lower bound on the distance from any point of it to any point of a wall,
    so that a straight segment through cells with clearance >= r keeps a disc of radius r
    clear: the grid's own ``wall_distance_m`` if it has one, else centre distances to the
    nearest occupied cell less a cell diagonal (both cells' points are within half of one)."""
    if grid.wall_distance_m is not None:
        return grid.wall_distance_m
    occupied = grid.classes == OCCUPIED
    if not occupied.any():
        return np.full(grid.shape, np.inf)
    centre_distance_m = ndimage.distance_transform_edt(~occupied) * grid.resolution_m
    return np.maximum(centre_distance_m - math.sqrt(2.0) * grid.resolution_m, 0.0)


class GridPlanner:
    """The inflated grid, the cost of each cell, and wavefronts from a start point."""

    def __init__(
        self,
        grid: CellGrid,
        *,
        robot_radius_m: float,
        margin_m: float = 0.01,
        wall_cost: float = 3.0,
        wall_cost_range_m: float = DEFAULT_WALL_COST_RANGE_M,
        unknown_cost: float | None = None,
        shortcut_margin_m: float = 0.0,
    ) -> None:
        """``wall_cost``: extra cost factor right at the inflated wall, falling linearly to 0
        at ``wall_cost_range_m`` further out; ``unknown_cost``: None blocks unknown cells, a
        factor (>= 1) lets paths cross them at that multiple of the cost;
        ``shortcut_margin_m``: extra clearance a straight segment measured on the map cells
        keeps (a long move strays further from its line than a step between two cells)."""
        self.grid = grid
        self.inflation_m = robot_radius_m + margin_m
        self.shortcut_clearance_m = self.inflation_m + shortcut_margin_m
        # Where the view measured walls on the finer map, the robot's centre may stand on a
        # cell whose centre point is clear (a whole-cell bound loses up to a cell's diagonal,
        # which closes corridors the robot fits through); straight segments are then checked
        # on the map cells too, so a path still keeps a disc of the inflation radius clear
        # (between two neighbouring centres, within a fifth of a cell of it).
        self.centre_clearance = grid.centre_wall_distance_m is not None
        self.clearance_m = (
            grid.centre_wall_distance_m
            if grid.centre_wall_distance_m is not None
            else wall_clearance_m(grid)
        )
        self.traversable = (self.clearance_m >= self.inflation_m) & (grid.classes != OCCUPIED)
        unknown = grid.classes == UNKNOWN
        if unknown_cost is None:
            self.traversable &= ~unknown
        nearness = np.clip(1.0 - (self.clearance_m - self.inflation_m) / wall_cost_range_m, 0, 1)
        self.cell_cost = 1.0 + wall_cost * nearness
        if unknown_cost is not None:
            self.cell_cost = np.where(unknown, self.cell_cost * unknown_cost, self.cell_cost)
        self._node_of = np.full(grid.shape, -1, dtype=np.int64)
        self._cells = np.argwhere(self.traversable)
        self._node_of[self._cells[:, 0], self._cells[:, 1]] = np.arange(len(self._cells))
        self._graph = self._build_graph()

    def _build_graph(self) -> coo_matrix:
        """Edges between 8-neighbouring traversable cells; a diagonal step needs both cells it
        passes between to be traversable too (no squeezing between two corners)."""
        t = self.traversable
        rows, cols = t.shape
        sources: list[np.ndarray] = []
        targets: list[np.ndarray] = []
        weights: list[np.ndarray] = []
        for dr, dc in _EDGE_OFFSETS:
            r0, r1 = 0, rows - dr
            c0, c1 = max(0, -dc), cols - max(0, dc)
            a = t[r0:r1, c0:c1]
            b = t[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            ok = a & b
            if dr and dc:
                ok &= t[r0 + dr : r1 + dr, c0:c1] & t[r0:r1, c0 + dc : c1 + dc]
            rr, cc = np.nonzero(ok)
            rr, cc = rr + r0, cc + c0
            step_m = math.hypot(dr, dc) * self.grid.resolution_m
            mean_cost = 0.5 * (self.cell_cost[rr, cc] + self.cell_cost[rr + dr, cc + dc])
            sources.append(self._node_of[rr, cc])
            targets.append(self._node_of[rr + dr, cc + dc])
            weights.append(step_m * mean_cost)
        n = len(self._cells)
        return coo_matrix(
            (np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))),
            shape=(n, n),
        )

    def is_traversable(self, row: int, col: int) -> bool:
        return self.grid.contains(row, col) and bool(self.traversable[row, col])

    def wavefront(self, start_m: tuple[float, float]) -> Wavefront | None:
        """Costs from the start to every cell; None when the start is not traversable."""
        row, col = self.grid.cell_of(*start_m)
        if not self.is_traversable(row, col):
            return None
        start = int(self._node_of[row, col])
        costs, predecessors = dijkstra(
            self._graph.tocsr(), directed=False, indices=start, return_predecessors=True
        )
        cost = np.full(self.grid.shape, np.inf)
        cost[self._cells[:, 0], self._cells[:, 1]] = costs
        return Wavefront(self, start_m, cost, np.asarray(predecessors))

    def plan(self, start_m: tuple[float, float], goal_m: tuple[float, float]) -> Path | None:
        """The cheapest path from start to goal, or None when the goal cannot be reached."""
        wave = self.wavefront(start_m)
        return None if wave is None else wave.path_to(goal_m)

    def nearest_traversable_m(
        self, point_m: tuple[float, float], within_m: float
    ) -> tuple[float, float] | None:
        """Centre of the traversable cell nearest to a point, if one lies within ``within_m``."""
        if not self.traversable.any():
            return None
        distance, (rows, cols) = ndimage.distance_transform_edt(
            ~self.traversable, return_indices=True
        )
        row, col = self.grid.cell_of(*point_m)
        if not self.grid.contains(row, col):
            return None
        if distance[row, col] * self.grid.resolution_m > within_m:
            return None
        return self.grid.centre_m(int(rows[row, col]), int(cols[row, col]))

    def segment_is_clear(self, a_m: np.ndarray, b_m: np.ndarray) -> bool:
        """Whether every cell a straight segment passes through is traversable."""
        rows, cols = self._segment_cells(a_m, b_m)
        if not (_inside(rows, cols, self.grid.shape) and self.traversable[rows, cols].all()):
            return False
        fine = self.grid.fine_wall_distance_m
        if fine is None or self.grid.fine_resolution_m is None:
            return True
        rows, cols = self._segment_cells(a_m, b_m, self.grid.fine_resolution_m, fine.shape[0])
        if not _inside(rows, cols, fine.shape):
            return False
        return bool((fine[rows, cols] >= self.shortcut_clearance_m).all())

    def _segment_cells(
        self,
        a_m: np.ndarray,
        b_m: np.ndarray,
        resolution_m: float | None = None,
        grid_rows: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cells under samples along a segment, a quarter of a cell apart (a corner clipped by
        less than that is within the margin of a traversable cell); by default the grid's
        cells, else those of ``grid_rows`` rows of ``resolution_m`` with the same origin."""
        res = self.grid.resolution_m if resolution_m is None else resolution_m
        n_rows = self.grid.shape[0] if grid_rows is None else grid_rows
        length_cells = float(np.hypot(*(b_m - a_m))) / res
        t = np.linspace(0.0, 1.0, max(2, math.ceil(length_cells * _SIMPLIFY_SAMPLES_PER_CELL) + 1))
        points = a_m[None, :] + t[:, None] * (b_m - a_m)[None, :]
        cols = np.floor((points[:, 0] - self.grid.origin_xy_m[0]) / res).astype(np.int64)
        rows_up = np.floor((points[:, 1] - self.grid.origin_xy_m[1]) / res).astype(np.int64)
        return n_rows - 1 - rows_up, cols

    def segment_cost(self, a_m: np.ndarray, b_m: np.ndarray) -> float:
        """Length times the mean cost factor of the cells under the segment."""
        rows, cols = self._segment_cells(a_m, b_m)
        return float(np.hypot(*(b_m - a_m))) * float(self.cell_cost[rows, cols].mean())


def _inside(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, ...]) -> bool:
    return bool(((rows >= 0) & (rows < shape[0]) & (cols >= 0) & (cols < shape[1])).all())


class Wavefront:
    """Dijkstra from one start: ``cost`` per cell (inf where unreachable), paths on demand."""

    def __init__(
        self,
        planner: GridPlanner,
        start_m: tuple[float, float],
        cost: np.ndarray,
        predecessors: np.ndarray,
    ) -> None:
        self.planner = planner
        self.start_m = start_m
        self.cost = cost
        self._predecessors = predecessors

    @property
    def reachable(self) -> np.ndarray:
        return np.isfinite(self.cost)

    def cost_to(self, point_m: tuple[float, float]) -> float:
        row, col = self.planner.grid.cell_of(*point_m)
        if not self.planner.grid.contains(row, col):
            return math.inf
        return float(self.cost[row, col])

    def path_to(self, goal_m: tuple[float, float]) -> Path | None:
        """The path to the cell holding ``goal_m``, simplified; None when it is unreachable."""
        planner = self.planner
        row, col = planner.grid.cell_of(*goal_m)
        if not planner.grid.contains(row, col) or not math.isfinite(self.cost[row, col]):
            return None
        nodes = [int(planner._node_of[row, col])]
        while True:
            previous = int(self._predecessors[nodes[-1]])
            if previous < 0:
                break
            nodes.append(previous)
        cells = planner._cells[np.array(nodes[::-1])]
        points = planner.grid.centres_m(cells[:, 0], cells[:, 1])
        costs = self.cost[cells[:, 0], cells[:, 1]]
        if planner.centre_clearance:
            # Only the centre of the start cell is known to be clear: the path goes through
            # it unless a straight move from the start itself is clear.
            points = np.vstack([np.asarray(self.start_m)[None, :], points])
            costs = np.concatenate([costs[:1], costs])
        else:
            points[0] = self.start_m
        waypoints = simplify(planner, points, costs)
        length_m = (
            float(np.hypot(*np.diff(waypoints, axis=0).T).sum()) if len(waypoints) > 1 else 0.0
        )
        return Path(waypoints, length_m, float(self.cost[row, col]))


def simplify(
    planner: GridPlanner, points_m: np.ndarray, costs: np.ndarray, tolerance: float = 0.02
) -> np.ndarray:
    """Line-of-sight simplification of a grid path ``points_m`` with wavefront ``costs``.

    A shortcut must be clear in the inflated grid and cost no more than what it replaces
    (so that it does not bring the path back along a wall), within ``tolerance`` and one
    cell: the sampled cost of a segment and the grid's edge costs differ by that much.
    First pass: from each corner, straight on to the last point in sight. Second pass:
    drop the corners whose neighbours see each other, until none is left to drop.
    """
    if len(points_m) <= 2:
        return points_m.copy()
    slack_m = planner.grid.resolution_m

    def shortcut(a: np.ndarray, b: np.ndarray, replaced: float) -> bool:
        if not planner.segment_is_clear(a, b):
            return False
        return planner.segment_cost(a, b) <= (1.0 + tolerance) * replaced + slack_m

    kept = [0]
    anchor = 0
    while anchor < len(points_m) - 1:
        reach = anchor + 1
        for candidate in range(anchor + 2, len(points_m)):
            replaced = float(costs[candidate] - costs[anchor])
            if not shortcut(points_m[anchor], points_m[candidate], replaced):
                break
            reach = candidate
        kept.append(reach)
        anchor = reach
    corners = [points_m[k] for k in kept]
    dropped = True
    while dropped and len(corners) > 2:
        dropped = False
        j = 1
        while j < len(corners) - 1:
            a, b, c = corners[j - 1], corners[j], corners[j + 1]
            replaced = planner.segment_cost(a, b) + planner.segment_cost(b, c)
            if shortcut(a, c, replaced):
                del corners[j]
                dropped = True
            else:
                j += 1
    return np.array(corners)
