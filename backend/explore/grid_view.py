"""The map as exploration sees it: occupancy classes on a grid placed in the map frame.

The live SLAM map of the EV3 is a star of one-cell rays: 36 beams 10 degrees
apart clear single 1 cm cells, and a wall cell needs two hits before it counts
as occupied. Frontiers on that map would be everywhere (every ray borders
unknown cells) and walls would be dotted lines. :func:`exploration_view`
turns it into a coarser grid that frontier detection and path planning can
agree on: a coarse cell is a wall when its fine cells hold wall evidence, free
when some of them were seen free, unknown otherwise; gaps between wall hits
are closed, and small enclosed unknown holes between rays count as seen.

Driving needs only to know that rays crossed a cell without hitting anything;
a map is complete only when most of each cell was seen. So the view keeps the
share of each cell's fine cells seen free, and :func:`well_seen` gives the
grid on which frontiers mean "not yet seen densely enough".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from backend.slam.grid_map import OccupancyGrid

OCCUPIED = 1
FREE = 0
UNKNOWN = -1

EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)
FOUR_NEIGHBOURS = ndimage.generate_binary_structure(2, 1)


@dataclass(frozen=True)
class CellGrid:
    """int8 classes rows-down (1 occupied, 0 free, -1 unknown), placed like an OccupancyGrid:
    ``origin_xy_m`` is the map-frame corner of the lower-left cell."""

    classes: np.ndarray
    origin_xy_m: tuple[float, float]
    resolution_m: float
    free_share: np.ndarray | None = None  # per cell, the share of the map cells it covers seen free
    # Per cell, a lower bound on the distance from any of its points to a wall, measured on
    # the finer map it was made from; None: planners measure it on these cells.
    wall_distance_m: np.ndarray | None = None
    # The same bound for the centre point of each cell, and per map cell (``fine_resolution_m``,
    # same lower-left corner) for every point of it: a planner may let the robot's centre
    # stand on a cell whose centre is clear and check its straight moves on the map cells.
    centre_wall_distance_m: np.ndarray | None = None
    fine_wall_distance_m: np.ndarray | None = None
    fine_resolution_m: float | None = None

    @classmethod
    def of(cls, grid: OccupancyGrid) -> CellGrid:
        """The SLAM map's own classes, at its own resolution."""
        return cls(grid.classes(), grid.origin_xy_m, grid.resolution_m)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.classes.shape[0]), int(self.classes.shape[1])

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the cell holding a map-frame point; may lie outside the grid."""
        col = math.floor((x_m - self.origin_xy_m[0]) / self.resolution_m)
        row_up = math.floor((y_m - self.origin_xy_m[1]) / self.resolution_m)
        return self.shape[0] - 1 - row_up, col

    def contains(self, row: int, col: int) -> bool:
        return 0 <= row < self.shape[0] and 0 <= col < self.shape[1]

    def centres_m(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Map-frame centres ``(K, 2)`` of cells given by row and column indices."""
        x = self.origin_xy_m[0] + (np.asarray(cols) + 0.5) * self.resolution_m
        y = self.origin_xy_m[1] + (self.shape[0] - 1 - np.asarray(rows) + 0.5) * self.resolution_m
        return np.stack([x, y], axis=-1).astype(np.float64)

    def centre_m(self, row: int, col: int) -> tuple[float, float]:
        x, y = self.centres_m(np.array(row), np.array(col))
        return float(x), float(y)


def exploration_view(
    grid: OccupancyGrid,
    *,
    cell_m: float = 0.04,
    wall_close_cells: int = 1,
    max_hole_cells: int = 9,
    max_wall_distance_m: float | None = None,
) -> CellGrid:
    """The SLAM map coarsened to about ``cell_m`` cells, for frontiers and planning.

    * wall: a fine cell is occupied, or two fine cells carry net hit evidence
      (the mapper's two-hit rule at the coarse scale: one IR outlier is no wall);
    * free: no wall and at least one fine cell seen free (the share of them is kept);
    * unknown cells within ``wall_close_cells`` of a wall become wall: hits on a
      wall seen from afar are several centimetres apart, and the unknown gaps
      between them are not openings (a real opening lets free rays through);
    * unknown holes of at most ``max_hole_cells`` cells enclosed by known cells
      become free: the gaps between rays that later scans crossed.

    The distance to walls is measured on the fine cells (``wall_distance_m``): on
    coarse cells alone, a wall would grow to whole cells and the planner would close
    openings the robot fits through. The coarse blocks keep the fine grid's lower-left
    corner, so a block factor that divides the SLAM tile size keeps them in place as the
    map grows. With ``max_wall_distance_m``, distances at or beyond it read as inf: a
    planner that looks no further (see ``view_updates.planner_reach_m``) decides the
    same, and a change in the map then changes the view only near it (``view_updates``
    keeps it up to date scan by scan). This function is the full computation, the
    reference for the incremental one.
    """
    return view_stages(
        grid,
        map_classes(grid),
        grid.log_odds > 0.0,
        cell_m=cell_m,
        wall_close_cells=wall_close_cells,
        max_hole_cells=max_hole_cells,
        max_wall_distance_m=max_wall_distance_m,
    ).view


@dataclass(frozen=True)
class ViewStages:
    """The view and the layers it was made from, which ``view_updates`` keeps to redo only
    the windows where the map changed."""

    view: CellGrid
    factor: int  # map cells per view cell, along each axis
    wall: np.ndarray  # per view cell: wall evidence in its map cells
    closed: np.ndarray  # per view cell: an unknown gap between walls, closed
    fine_walls: np.ndarray  # per map cell: what the wall distances are measured from


def view_stages(
    grid: OccupancyGrid,
    fine_classes: np.ndarray,
    hits: np.ndarray,
    *,
    cell_m: float,
    wall_close_cells: int,
    max_hole_cells: int,
    max_wall_distance_m: float | None,
) -> ViewStages:
    """:func:`exploration_view` from the map's classes and hit mask, with its stages."""
    factor = block_factor(cell_m, grid.resolution_m)
    classes_blocks, hits_blocks = fine_blocks(fine_classes, hits, factor)
    wall, free_share = block_evidence(classes_blocks, hits_blocks)
    classes, closed = coarse_classes(wall, free_share, wall_close_cells, max_hole_cells)
    walls = fine_walls(hits_blocks, wall, closed)
    fine_distance_m = fine_wall_distance_m(walls, grid.resolution_m, max_wall_distance_m)
    wall_distance_m, centre_wall_distance_m = block_wall_distances_m(fine_distance_m, factor)
    view = CellGrid(
        classes,
        grid.origin_xy_m,
        grid.resolution_m * factor,
        free_share,
        wall_distance_m=wall_distance_m,
        centre_wall_distance_m=centre_wall_distance_m,
        fine_wall_distance_m=fine_distance_m,
        fine_resolution_m=grid.resolution_m,
    )
    return ViewStages(view, factor, wall, closed, walls)


# The stages of the view, each local, so that ``view_updates`` can run them on a window.


def block_factor(cell_m: float, resolution_m: float) -> int:
    """Fine cells per side of a view cell."""
    return max(1, round(cell_m / resolution_m))


def map_classes(grid: OccupancyGrid) -> np.ndarray:
    """``grid.classes()`` in a third of the time (it runs on the whole map every scan)."""
    if not grid.occupied_log_odds > grid.free_log_odds:
        return grid.classes()
    occupied = (grid.log_odds >= grid.occupied_log_odds).view(np.int8)
    not_free = (~(grid.log_odds <= grid.free_log_odds)).view(np.int8)
    # 1 - 1 for occupied cells (never free with these thresholds), 0 - 0 free, 0 - 1 unknown.
    return occupied * np.int8(2) - not_free


def fine_blocks(
    fine_classes: np.ndarray, hits: np.ndarray, factor: int, pad_top: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Classes and hit mask as blocks ``(rows, factor, cols, factor)``, padded with unknown
    cells without hits at the top and on the right (the lower-left corner, the origin, stays
    where it is); ``pad_top``: rows to pad at the top (default: up to a whole block)."""
    rows, cols = fine_classes.shape
    top = -rows % factor if pad_top is None else pad_top
    padding = ((top, 0), (0, -cols % factor))
    blocks = ((rows + top) // factor, factor, (cols + padding[1][1]) // factor, factor)
    classes_blocks = np.pad(fine_classes, padding, constant_values=UNKNOWN).reshape(blocks)
    return classes_blocks, np.pad(hits, padding).reshape(blocks)


def block_evidence(
    classes_blocks: np.ndarray, hits_blocks: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per block: wall (an occupied cell or two hits) and the share of its cells seen free."""
    wall = (_block_count(classes_blocks == OCCUPIED) > 0) | (_block_count(hits_blocks) >= 2)
    cells = classes_blocks.shape[1] * classes_blocks.shape[3]
    return wall, _block_count(classes_blocks == FREE) / cells


def _block_count(mask_blocks: np.ndarray) -> np.ndarray:
    """True cells per block of ``(rows, f, cols, f)``: a sum of strided slices, several times
    faster than a reduction over the short block axes."""
    rows, f, cols, _ = mask_blocks.shape
    count = np.zeros((rows, cols), dtype=np.int32)
    for i in range(f):
        for j in range(f):
            count += mask_blocks[:, i, :, j]
    return count


def coarse_classes(
    wall: np.ndarray, free_share: np.ndarray, wall_close_cells: int, max_hole_cells: int
) -> tuple[np.ndarray, np.ndarray]:
    """The view's classes, and the unknown cells closed into walls."""
    classes = np.full(wall.shape, UNKNOWN, dtype=np.int8)
    classes[free_share > 0.0] = FREE
    classes[wall] = OCCUPIED
    closed = np.zeros_like(wall)
    if wall_close_cells > 0 and wall.any():
        unknown = classes == UNKNOWN
        closed = ndimage.binary_dilation(
            wall, EIGHT_NEIGHBOURS, iterations=wall_close_cells, mask=unknown | wall
        )
        closed &= unknown
        classes[closed] = OCCUPIED
    if max_hole_cells > 0:
        classes[small_enclosed_holes(classes == UNKNOWN, max_hole_cells)] = FREE
    return classes, closed


def fine_walls(hits_blocks: np.ndarray, wall: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """Walls at the fine scale, rows-down ``(rows * factor, cols * factor)``: the hits inside
    wall blocks, and closed gaps as whole blocks."""
    rows, f, cols, _ = hits_blocks.shape
    walls = (hits_blocks & wall[:, None, :, None]) | closed[:, None, :, None]
    return walls.reshape(rows * f, cols * f)


def fine_wall_distance_m(
    walls: np.ndarray, resolution_m: float, max_wall_distance_m: float | None = None
) -> np.ndarray:
    """Per fine cell, a lower bound on the distance from any point of it to any point of a
    wall cell: centre distances less a diagonal; at or beyond ``max_wall_distance_m``, inf."""
    if not walls.any():
        return np.full(walls.shape, np.inf)
    distance_m = ndimage.distance_transform_edt(~walls) * resolution_m
    distance_m = np.maximum(distance_m - math.sqrt(2.0) * resolution_m, 0.0)
    if max_wall_distance_m is not None:
        distance_m[distance_m >= max_wall_distance_m] = np.inf
    return distance_m


def block_wall_distances_m(
    fine_distance_m: np.ndarray, factor: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per block, the bound for all its points (the least over its cells) and for its centre.

    The centre of a block is a point of each of its middle cells (the one in the middle for
    an odd factor, the four around its centre for an even one): every one's bound holds."""
    # Reduced along columns, then rows, over strided slices: a reduction over the short block
    # axes of a (rows, f, cols, f) reshape is several times slower.
    middle = range((factor - 1) // 2, factor // 2 + 1)
    least = _reduce_blocks(np.minimum, fine_distance_m, factor, range(factor))
    centre = _reduce_blocks(np.maximum, fine_distance_m, factor, middle)
    return least, centre


def _reduce_blocks(ufunc: np.ufunc, fine: np.ndarray, factor: int, offsets: range) -> np.ndarray:
    """``ufunc`` over the cells of each block at the given row and column offsets in it."""
    by_cols = fine[:, offsets[0] :: factor].copy()
    for j in offsets[1:]:
        ufunc(by_cols, fine[:, j::factor], out=by_cols)
    out = by_cols[offsets[0] :: factor].copy()
    for i in offsets[1:]:
        ufunc(out, by_cols[i::factor], out=out)
    return out


def well_seen(
    view: CellGrid, min_free_share: float, *, min_wall_distance_m: float = 0.0
) -> CellGrid:
    """The view with free cells seen less than ``min_free_share`` marked unknown: frontiers on
    it lead to the places where the map still has gaps between rays, not only to unseen space.

    Cells closer than ``min_wall_distance_m`` to a wall (the robot's radius: no robot
    stands there) count as seen once a ray crossed them: scans from where the robot can
    stand fill them in as far as they will, and chasing them finds walls that shift by a
    cell from one best particle to the next. Cells without a share stay as they are.
    """
    if view.free_share is None or min_free_share <= 0.0:
        return view
    sparse = (view.classes == FREE) & (view.free_share > 0.0) & (view.free_share < min_free_share)
    if min_wall_distance_m > 0.0 and view.wall_distance_m is not None:
        sparse &= view.wall_distance_m >= min_wall_distance_m
    classes = view.classes.copy()
    classes[sparse] = UNKNOWN
    return dataclasses.replace(view, classes=classes)


def small_enclosed_holes(unknown: np.ndarray, max_cells: int) -> np.ndarray:
    """Unknown components (4-connected) of at most ``max_cells`` that do not touch the border."""
    labels, count = ndimage.label(unknown, FOUR_NEIGHBOURS)
    if count == 0:
        return np.zeros(unknown.shape, dtype=bool)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    small = sizes <= max_cells
    small[0] = False
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small[border] = False
    return small[labels]
