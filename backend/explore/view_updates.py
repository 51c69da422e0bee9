"""The exploration view kept up to date scan by scan: recompute only around what changed.

:func:`~backend.explore.grid_view.exploration_view` costs O(map) (above all the distance
transform on the 1 cm map), and the explorer and go-to call it on every scan: late in a
long run the view cost several times what the whole scan cost early on. Every stage of
the view is local once the wall distances are capped (``max_wall_distance_m``, see
:func:`planner_reach_m`): a block's evidence depends on its own fine cells, the closing
of gaps on blocks ``wall_close_cells`` away, a small enclosed hole on blocks
``max_hole_cells`` away, a capped distance on fine walls at most the cap away. So
:class:`IncrementalView` diffs the new map against the last one and runs each stage on
a window around the blocks whose inputs changed: a window grown by twice the stage's
radius gives the right result on the changed box grown once, which is pasted over the
last view. The view it returns equals ``exploration_view`` with the same cap, cell for
cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.explore.grid_view import (
    UNKNOWN,
    CellGrid,
    block_evidence,
    block_wall_distances_m,
    coarse_classes,
    fine_blocks,
    fine_wall_distance_m,
    fine_walls,
    map_classes,
    view_stages,
)
from backend.explore.path_planning import DEFAULT_WALL_COST_RANGE_M
from backend.slam.grid_map import OccupancyGrid

# Beyond the farthest distance the planner compares with: its cost term, 1 - (d - inflation)
# / range, must reach 0 exactly (not 1e-17) at the cap, or the costs would differ by a hair.
_REACH_SLACK_M = 0.01

Box = tuple[int, int, int, int]  # rows [r0, r1), cols [c0, c1), in blocks unless said


def planner_reach_m(
    inflation_m: float,
    shortcut_margin_m: float = 0.0,
    wall_cost_range_m: float = DEFAULT_WALL_COST_RANGE_M,
) -> float:
    """A wall-distance cap beyond which a GridPlanner with these settings decides the same:
    its cells are traversable from ``inflation_m`` on, cost more up to ``wall_cost_range_m``
    further out, and its shortcuts need ``inflation_m + shortcut_margin_m``."""
    return inflation_m + max(wall_cost_range_m, shortcut_margin_m) + _REACH_SLACK_M


@dataclass(frozen=True)
class _Settings:
    """What the view is made with besides the map: any change means a full rebuild."""

    cell_m: float
    wall_close_cells: int
    max_hole_cells: int
    max_wall_distance_m: float


@dataclass
class UpdateStats:
    """What the last call did, for tests and profiles."""

    kind: str = "none"  # "full", "window", "grown" (the map grew) or "unchanged"
    changed_cells: int = 0  # fine cells whose class or hit changed
    distance_cells: int = 0  # fine cells the distance transform ran on


class IncrementalView:
    """``exploration_view`` of a map that changes a little between calls, at the cost of the
    change: the explorer and go-to keep one each and call :meth:`view` after every scan.

    A map that grew by whole blocks (the live map grows by tiles) is updated too: the
    last view is placed in the larger frame and the band along its old edges computed
    again (an unknown region there may now be an enclosed hole). It falls back to the
    full computation on any other change of shape, origin or resolution, when the
    settings changed, or when the windows would cover more than ``full_share`` of the
    map. The views it returned stay as they were (it copies before it pastes)."""

    def __init__(self, *, full_share: float = 0.5) -> None:
        self.full_share = full_share
        self.stats = UpdateStats()
        self._settings: _Settings | None = None
        self._view: CellGrid | None = None
        # The stages of the last view: the map's classes and hits, and per block the walls and
        # closed gaps; the fine walls; blocks per view cell, rows of padding at the top, and
        # the reach of a fine wall's distances in blocks; the old edges of a grown map.
        self._fine_classes: np.ndarray
        self._hits: np.ndarray
        self._wall: np.ndarray
        self._closed: np.ndarray
        self._walls: np.ndarray
        self._factor: int
        self._pad_top: int
        self._edt_blocks: int
        self._old_edges: list[Box] = []

    def view(
        self,
        grid: OccupancyGrid,
        *,
        cell_m: float = 0.04,
        wall_close_cells: int = 1,
        max_hole_cells: int = 9,
        max_wall_distance_m: float,
    ) -> CellGrid:
        """``exploration_view(grid, …, max_wall_distance_m=…)``, updated from the last call."""
        if not (max_wall_distance_m > 0.0 and math.isfinite(max_wall_distance_m)):
            raise ValueError("an incremental view needs a finite positive max_wall_distance_m")
        settings = _Settings(cell_m, wall_close_cells, max_hole_cells, max_wall_distance_m)
        fine_classes, hits = map_classes(grid), grid.log_odds > 0.0
        view = self._view
        if settings != self._settings or view is None:
            self._settings = settings
            return self._rebuild(grid, fine_classes, hits)
        edges: list[Box] = []
        kind = "window"
        if grid.shape != self._fine_classes.shape or grid.origin_xy_m != view.origin_xy_m:
            if grid.resolution_m != view.fine_resolution_m or not self._grow(grid):
                return self._rebuild(grid, fine_classes, hits)
            edges, kind = self._old_edges, "grown"
        changed = fine_classes != self._fine_classes
        changed |= hits != self._hits
        self._fine_classes, self._hits = fine_classes, hits
        boxes = list(edges)
        changed_box = _true_box(changed)
        if changed_box is not None:
            boxes += self._changed_boxes(changed, changed_box)
        self.stats = UpdateStats(kind, int(np.count_nonzero(changed)) if changed_box else 0)
        if not boxes:
            self.stats.kind = "unchanged"
            assert self._view is not None
            return self._view
        blocks = self._wall.size
        if sum(_area(box) for box in boxes) > self.full_share * blocks:
            return self._rebuild(grid, fine_classes, hits)
        self._update(boxes, edges)
        assert self._view is not None
        return self._view

    # ------------------------------------------------------------------ full rebuild

    def _rebuild(self, grid: OccupancyGrid, fine_classes: np.ndarray, hits: np.ndarray) -> CellGrid:
        """The view from scratch, as ``exploration_view`` makes it, keeping its stages."""
        s = self._settings
        assert s is not None
        stages = view_stages(
            grid,
            fine_classes,
            hits,
            cell_m=s.cell_m,
            wall_close_cells=s.wall_close_cells,
            max_hole_cells=s.max_hole_cells,
            max_wall_distance_m=s.max_wall_distance_m,
        )
        f = self._factor = stages.factor
        self._pad_top = -grid.shape[0] % f
        self._fine_classes, self._hits = fine_classes, hits
        self._wall, self._closed, self._walls = stages.wall, stages.closed, stages.fine_walls
        # In blocks: a fine wall changes capped distances only this close to it (the cap,
        # the diagonal taken off, a cell for rounding).
        edt_cells = math.ceil(s.max_wall_distance_m / grid.resolution_m + math.sqrt(2.0)) + 1
        self._edt_blocks = -(-edt_cells // f)
        self._view = stages.view
        fine_m = stages.view.fine_wall_distance_m
        assert fine_m is not None
        self.stats = UpdateStats("full", fine_classes.size, fine_m.size)
        return self._view

    # ------------------------------------------------------------------ a grown map

    def _grow(self, grid: OccupancyGrid) -> bool:
        """Place the last view and its stages in the frame of ``grid``, which holds the last
        map at a whole number of blocks from its corner; False if it does not. What lies
        beyond the old map counts as unknown without hits, as the padding of partial
        blocks did; the old edges that moved are kept in ``_old_edges``."""
        view, f = self._view, self._factor
        assert view is not None
        old_rows, old_cols = self._fine_classes.shape
        rows, cols = grid.shape
        res = grid.resolution_m
        shift_x = (view.origin_xy_m[0] - grid.origin_xy_m[0]) / res
        shift_y = (view.origin_xy_m[1] - grid.origin_xy_m[1]) / res
        left, below = round(shift_x), round(shift_y)
        if (
            abs(shift_x - left) > 1e-6
            or abs(shift_y - below) > 1e-6
            or left % f
            or below % f
            or left < 0
            or below < 0
            or left + old_cols > cols
            or below + old_rows > rows
        ):
            return False
        top = rows - below - old_rows  # fine rows above the old map
        pad_top = -rows % f
        block_top = (top + pad_top - self._pad_top) // f  # blocks above the old ones
        block_left = left // f
        old_blocks = self._wall.shape
        blocks = ((rows + pad_top) // f, (cols + -cols % f) // f)
        at_blocks = _slices(
            (block_top, block_top + old_blocks[0], block_left, block_left + old_blocks[1])
        )
        at_fine = _slices(_scaled(_box_of(at_blocks), f))
        at_map = _slices((top, top + old_rows, left, left + old_cols))
        fine_shape = (blocks[0] * f, blocks[1] * f)
        assert view.free_share is not None and view.fine_wall_distance_m is not None
        assert view.wall_distance_m is not None and view.centre_wall_distance_m is not None
        self._fine_classes = _placed(self._fine_classes, (rows, cols), at_map, UNKNOWN)
        self._hits = _placed(self._hits, (rows, cols), at_map, False)
        self._wall = _placed(self._wall, blocks, at_blocks, False)
        self._closed = _placed(self._closed, blocks, at_blocks, False)
        self._walls = _placed(self._walls, fine_shape, at_fine, False)
        self._view = CellGrid(
            _placed(view.classes, blocks, at_blocks, UNKNOWN),
            grid.origin_xy_m,
            view.resolution_m,
            _placed(view.free_share, blocks, at_blocks, 0.0),
            wall_distance_m=_placed(view.wall_distance_m, blocks, at_blocks, np.inf),
            centre_wall_distance_m=_placed(view.centre_wall_distance_m, blocks, at_blocks, np.inf),
            fine_wall_distance_m=_placed(view.fine_wall_distance_m, fine_shape, at_fine, np.inf),
            fine_resolution_m=res,
        )
        self._pad_top = pad_top
        # The old edges that are no longer the map's, one block on either side: an unknown
        # region that touched them was no hole and may be one now, and the distances and
        # closed gaps beyond them were never computed.
        r0, r1, c0, c1 = _box_of(at_blocks)
        span_rows = (max(0, r0 - 1), min(blocks[0], r1 + 1))
        span_cols = (max(0, c0 - 1), min(blocks[1], c1 + 1))
        self._old_edges = [
            box
            for moved, box in (
                (r0 > 0, (r0 - 1, r0 + 1, *span_cols)),
                (r1 < blocks[0], (r1 - 1, r1 + 1, *span_cols)),
                (c0 > 0, (*span_rows, c0 - 1, c0 + 1)),
                (c1 < blocks[1], (*span_rows, c1 - 1, c1 + 1)),
            )
            if moved
        ]
        return True

    # ------------------------------------------------------------------ windows

    def _update(self, boxes: list[Box], edges: list[Box]) -> None:
        """Run the stages on windows around the boxes of blocks whose fine cells changed
        (every stage over all boxes before the next: their windows may overlap); the
        distances also around ``edges``."""
        s, view, f = self._settings, self._view, self._factor
        assert s is not None and view is not None and view.free_share is not None
        shape = self._wall.shape
        # Block evidence: only the changed blocks themselves.
        free_share = view.free_share.copy()
        for box in boxes:
            classes_blocks, hits_blocks = self._blocks(box)
            self._wall[_slices(box)], free_share[_slices(box)] = block_evidence(
                classes_blocks, hits_blocks
            )
        # Classes: closing reaches wall_close_cells, holes max_hole_cells further.
        radius = s.wall_close_cells + s.max_hole_cells
        classes = view.classes.copy()
        for box in boxes:
            window, inner = _grown(box, 2 * radius, shape), _grown(box, radius, shape)
            classes_w, closed_w = coarse_classes(
                self._wall[_slices(window)],
                free_share[_slices(window)],
                s.wall_close_cells,
                s.max_hole_cells,
            )
            classes[_slices(inner)] = classes_w[_slices(_within(inner, window))]
            self._closed[_slices(inner)] = closed_w[_slices(_within(inner, window))]
        # Fine walls change where hits, walls or closed gaps did: the box grown by the closing.
        seeds = np.zeros(shape, dtype=bool)  # blocks whose fine walls changed
        for box in boxes:
            walls_box = _grown(box, s.wall_close_cells, shape)
            _, hits_blocks = self._blocks(walls_box)
            b = _slices(walls_box)
            new_walls = fine_walls(hits_blocks, self._wall[b], self._closed[b])
            fine_box = _slices(_scaled(walls_box, f))
            diff = new_walls != self._walls[fine_box]
            rows, cols = walls_box[1] - walls_box[0], walls_box[3] - walls_box[2]
            seeds[b] |= diff.reshape(rows, f, cols, f).any(axis=(1, 3))
            self._walls[fine_box] = new_walls
        for box in edges:
            seeds[_slices(box)] = True
        distances = (view.fine_wall_distance_m, view.wall_distance_m, view.centre_wall_distance_m)
        if seeds.any():
            distances = self._distances(seeds)
        fine_m, wall_m, centre_m = distances
        self._view = CellGrid(
            classes,
            view.origin_xy_m,
            view.resolution_m,
            free_share,
            wall_distance_m=wall_m,
            centre_wall_distance_m=centre_m,
            fine_wall_distance_m=fine_m,
            fine_resolution_m=view.fine_resolution_m,
        )

    def _distances(self, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The capped distances again within reach of the blocks whose fine walls changed
        (``seeds``), on windows reaching twice as far: one per part of a cover of the seeds
        by boxes, so that walls far apart do not make one window of the map."""
        s, view, f = self._settings, self._view, self._factor
        assert s is not None and view is not None and view.fine_resolution_m is not None
        assert view.fine_wall_distance_m is not None
        assert view.wall_distance_m is not None and view.centre_wall_distance_m is not None
        shape, reach = seeds.shape, self._edt_blocks
        fine_m = view.fine_wall_distance_m.copy()
        wall_m = view.wall_distance_m.copy()
        centre_m = view.centre_wall_distance_m.copy()
        whole = (0, shape[0], 0, shape[1])
        seed_box = _true_box(seeds)
        assert seed_box is not None
        cost, parts = _cover(seeds, seed_box, reach, shape)
        if cost > self.full_share * seeds.size:
            parts = [whole]
        for part in parts:
            box, window = _grown(part, reach, shape), _grown(part, 2 * reach, shape)
            computed = fine_wall_distance_m(
                self._walls[_slices(_scaled(window, f))],
                view.fine_resolution_m,
                s.max_wall_distance_m,
            )
            pasted = computed[_slices(_scaled(_within(box, window), f))]
            fine_m[_slices(_scaled(box, f))] = pasted
            wall_m[_slices(box)], centre_m[_slices(box)] = block_wall_distances_m(pasted, f)
            self.stats.distance_cells += computed.size
        return fine_m, wall_m, centre_m

    def _changed_boxes(self, changed: np.ndarray, bounds: Box) -> list[Box]:
        """Boxes of blocks holding the changed fine cells (``bounds`` holds them, in fine
        cells), split where changes lie far apart (an edit here, a particle's map there)."""
        s, f, top = self._settings, self._factor, self._pad_top
        assert s is not None
        r0, r1, c0, c1 = bounds
        blocks = ((r0 + top) // f, (r1 - 1 + top) // f + 1, c0 // f, (c1 - 1) // f + 1)
        # The changes in those blocks, padded as fine_blocks pads the map.
        first_row = blocks[0] * f - top
        part = changed[max(0, first_row) : blocks[1] * f - top, blocks[2] * f : blocks[3] * f]
        part = np.pad(part, ((max(0, -first_row), 0), (0, -part.shape[1] % f)))
        rows, cols = blocks[1] - blocks[0], blocks[3] - blocks[2]
        shape = (int(self._wall.shape[0]), int(self._wall.shape[1]))
        seeds = np.zeros(shape, dtype=bool)
        seeds[_slices(blocks)] = part.reshape(rows, f, cols, f).any(axis=(1, 3))
        return _cover(seeds, blocks, s.wall_close_cells + s.max_hole_cells, shape)[1]

    def _blocks(self, box: Box) -> tuple[np.ndarray, np.ndarray]:
        """The fine classes and hits of a box of blocks, as ``fine_blocks`` pads them."""
        f, pad_top = self._factor, self._pad_top
        r0, r1, c0, c1 = box
        top = r0 * f - pad_top
        rows = slice(max(0, top), r1 * f - pad_top)
        cols = slice(c0 * f, c1 * f)
        return fine_blocks(
            self._fine_classes[rows, cols], self._hits[rows, cols], f, pad_top=max(0, -top)
        )


def _cover(
    seeds: np.ndarray, box: Box, reach: int, shape: tuple[int, int]
) -> tuple[int, list[Box]]:
    """Boxes holding every seed in ``box``, each to be computed on itself grown by twice
    ``reach``, and what they cost (blocks in their windows): the seeds' box cut in two
    across its widest gap of seedless rows or columns while that costs less (edits far
    apart, a particle's map that differs in two places)."""
    tight = _true_box(seeds[_slices(box)])
    if tight is None:
        return 0, []
    r0, r1, c0, c1 = tight[0] + box[0], tight[1] + box[0], tight[2] + box[2], tight[3] + box[2]
    cost = _area(_grown((r0, r1, c0, c1), 2 * reach, shape))
    inside = seeds[r0:r1, c0:c1]
    widest, cut = reach, None  # narrower gaps hardly pay for two windows
    for axis in (0, 1):
        used = np.flatnonzero(inside.any(axis=1 - axis))
        steps = np.diff(used)
        if len(steps) and int(steps.max()) - 1 >= widest:
            at = int(steps.argmax())
            widest, cut = int(steps[at]) - 1, (axis, int(used[at]) + 1)
    if cut is None:
        return cost, [(r0, r1, c0, c1)]
    axis, at = cut
    halves = (
        ((r0, r0 + at, c0, c1), (r0 + at, r1, c0, c1))
        if axis == 0
        else ((r0, r1, c0, c0 + at), (r0, r1, c0 + at, c1))
    )
    first, second = (_cover(seeds, half, reach, shape) for half in halves)
    if first[0] + second[0] < cost:
        return first[0] + second[0], first[1] + second[1]
    return cost, [(r0, r1, c0, c1)]


def _placed(
    array: np.ndarray, shape: tuple[int, int], at: tuple[slice, slice], fill: float
) -> np.ndarray:
    """``array`` at ``at`` in a new array of ``shape`` filled with ``fill``."""
    out = np.full(shape, fill, dtype=array.dtype)
    out[at] = array
    return out


def _true_box(mask: np.ndarray) -> Box | None:
    """The bounding box of the true cells, or None."""
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _grown(box: Box, cells: int, shape: tuple[int, int]) -> Box:
    """The box grown by ``cells`` on every side, clipped to the grid.

    Clipped at the map's edge, a window's edge is the map's: each stage treats it as the
    full view does (nothing beyond, and an unknown region touching it is no hole). Inside
    the map, results within the stage's radius of the window's edge may be wrong (an
    unknown region cut off by the window looks small and enclosed); the box written back
    keeps that far away from it."""
    r0, r1, c0, c1 = box
    return (
        max(0, r0 - cells),
        min(shape[0], r1 + cells),
        max(0, c0 - cells),
        min(shape[1], c1 + cells),
    )


def _within(box: Box, window: Box) -> Box:
    """``box`` in the coordinates of ``window`` (which holds it)."""
    return box[0] - window[0], box[1] - window[0], box[2] - window[2], box[3] - window[2]


def _scaled(box: Box, factor: int) -> Box:
    """A box of blocks as a box of fine cells."""
    return box[0] * factor, box[1] * factor, box[2] * factor, box[3] * factor


def _slices(box: Box) -> tuple[slice, slice]:
    return slice(box[0], box[1]), slice(box[2], box[3])


def _box_of(at: tuple[slice, slice]) -> Box:
    return int(at[0].start), int(at[0].stop), int(at[1].start), int(at[1].stop)


def _area(box: Box) -> int:
    return (box[1] - box[0]) * (box[3] - box[2])
