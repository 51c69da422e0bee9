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
    map grows.
    """
    factor = max(1, round(cell_m / grid.resolution_m))
    fine_classes = grid.classes()
    rows, cols = fine_classes.shape
    coarse_rows, coarse_cols = -(-rows // factor), -(-cols // factor)
    # Pad at the top and on the right: the lower-left corner, the origin, stays where it is.
    padding = ((coarse_rows * factor - rows, 0), (0, coarse_cols * factor - cols))
    blocks = (coarse_rows, factor, coarse_cols, factor)
    classes_blocks = np.pad(fine_classes, padding, constant_values=UNKNOWN).reshape(blocks)
    hits_blocks = np.pad(grid.log_odds > 0.0, padding).reshape(blocks)

    wall = (classes_blocks == OCCUPIED).any(axis=(1, 3)) | (hits_blocks.sum(axis=(1, 3)) >= 2)
    free_share = (classes_blocks == FREE).mean(axis=(1, 3))
    seen_free = free_share > 0.0
    classes = np.full((coarse_rows, coarse_cols), UNKNOWN, dtype=np.int8)
    classes[seen_free] = FREE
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
    # Walls at the fine scale: the hits inside wall blocks, and closed gaps as whole blocks.
    fine_walls = (hits_blocks & wall[:, None, :, None]) | closed[:, None, :, None]
    fine_distance_m = _fine_wall_distance_m(fine_walls, grid.resolution_m)
    by_block = fine_distance_m.reshape(coarse_rows, factor, coarse_cols, factor)
    # The centre of a block is a point of each of its middle cells (the one in the middle for
    # an odd factor, the four around its centre for an even one): every one's bound holds.
    middle = slice((factor - 1) // 2, factor // 2 + 1)
    return CellGrid(
        classes,
        grid.origin_xy_m,
        grid.resolution_m * factor,
        free_share,
        wall_distance_m=by_block.min(axis=(1, 3)),
        centre_wall_distance_m=by_block[:, middle, :, middle].max(axis=(1, 3)),
        fine_wall_distance_m=fine_distance_m,
        fine_resolution_m=grid.resolution_m,
    )


def _fine_wall_distance_m(fine_walls: np.ndarray, resolution_m: float) -> np.ndarray:
    """Per fine cell of ``fine_walls`` (rows, f, cols, f), a lower bound on the distance from
    any point of it to any point of a wall cell: centre distances less a diagonal."""
    rows, f, cols, _ = fine_walls.shape
    walls = np.broadcast_to(fine_walls, (rows, f, cols, f)).reshape(rows * f, cols * f)
    if not walls.any():
        return np.full(walls.shape, np.inf)
    distance_m = ndimage.distance_transform_edt(~walls) * resolution_m
    return np.maximum(distance_m - math.sqrt(2.0) * resolution_m, 0.0)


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
