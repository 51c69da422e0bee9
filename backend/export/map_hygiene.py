"""Map hygiene for the exports: lone occupied dots and free rays beyond the walls become unknown.

A scan's stray hit leaves a lone occupied dot that a ROS planner treats as an obstacle,
and a beam that slips between a wall's hits (or reads too long) leaves a line of free
cells, one cell wide, running from the wall out into unknown space. Neither is
something the robot saw consistently. Both are removed from the exported map (every
file of ``map_files``), the cells becoming unknown; the SLAM map itself, the live view
and the explorer keep them. Two rules, one length ``NEAR_WALL_M`` (5 cm, ``k`` cells:
``max(1, round(0.05 m / resolution))``, so 5 at 1 cm and 1, the 8-neighbourhood, at 5 cm):

1. **Lone occupied cells.** An 8-connected group of at most ``LONE_MAX_CELLS`` (2)
   occupied cells with no other occupied cell within ``k`` cells (the (2k+1)² square
   around each of its cells) is removed. Walls stay even where their hits are sparse: at
   1 cm the simulated IR's walls are dotted lines of hits a few cm apart, and the plain
   8-neighbour rule would take up to two fifths of a map's occupied cells (288 of 737 in
   an office run), most of them on a true wall. A group is kept all the same when one of
   its cells is *confirmed*: log-odds at least ``CONFIRMED_FACTOR`` (2) times the
   occupied threshold (about twice the hits that make a cell occupied), as a chair leg
   seen from many poses is (BreezySLAM's exp1 room at 5 cm has a grid of them).
2. **Free rays beyond the walls.** A free cell is *thick* if it lies in a 2 x 2 block of
   free cells (a corridor two cells wide is thick throughout), *thin* otherwise. The
   free cells farther than ``k`` cells from every occupied cell (after rule 1) fall into
   8-connected pieces; the wall zone around the hits cuts a ray that crosses a wall off
   from the free space the robot stands in. A piece without a single thick cell is a
   ray (or a few) beyond a wall: it is removed, with the thin cells 8-connected to it
   through the wall zone (the ray's stretch from the wall out). Rays into unexplored
   space through an opening, which no wall cuts off, stay, as does all thick free space.

Both rules only remove cells, and what they leave is left alone by a second pass (the
exports clean a grid more than once; the grid ``map_files.grid_from_matrix`` rebuilds from
a cleaned ``map.npy`` has every occupied cell confirmed, so its quads tree holds exactly
the matrix's cells). numpy and scipy only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from backend.slam.grid_map import OccupancyGrid

NEAR_WALL_M = 0.05  # occupied cells closer than this belong to one wall; its zone reaches this far
LONE_MAX_CELLS = 2  # a group of occupied cells this small, alone in its square, is a stray hit
CONFIRMED_FACTOR = 2.0  # ... unless hit this many times as much as the occupied threshold asks
FREE, OCCUPIED, UNKNOWN = 0, 1, -1  # OccupancyGrid.classes()
_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class Cleaning:
    """What :func:`clean_classes` removed (rows-down masks, true where a cell became unknown)."""

    lone_occupied: np.ndarray
    free_rays: np.ndarray

    @property
    def removed(self) -> np.ndarray:
        return self.lone_occupied | self.free_rays

    def counts(self) -> dict[str, int]:
        return {
            "lone_occupied": int(self.lone_occupied.sum()),
            "free_rays": int(self.free_rays.sum()),
        }


def reach_cells(resolution_m: float) -> int:
    """``k``: NEAR_WALL_M in cells, at least one."""
    return max(1, round(NEAR_WALL_M / resolution_m))


def square_counts(mask: np.ndarray, k: int) -> np.ndarray:
    """int per cell: how many cells of ``mask`` lie in the (2k+1)² square centred on it."""
    ones = np.ones(2 * k + 1, dtype=np.int32)
    rows = ndimage.correlate1d(mask.astype(np.int32), ones, axis=0, mode="constant")
    return ndimage.correlate1d(rows, ones, axis=1, mode="constant")


def lone_occupied(occupied: np.ndarray, k: int, confirmed: np.ndarray | None = None) -> np.ndarray:
    """Rule 1: the cells of the groups (8-connected) of at most LONE_MAX_CELLS occupied cells
    with no other occupied cell within ``k`` cells of any of theirs, and none ``confirmed``."""
    labels, count = ndimage.label(occupied, structure=_EIGHT)
    if count == 0:
        return np.zeros_like(occupied)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    # A group's cells are all within one cell of another of its own (k >= 1): a group is
    # alone exactly when each of its squares holds just the group's cells.
    crowded = occupied & (square_counts(occupied, k) != sizes[labels])
    has_company = np.bincount(labels[crowded], minlength=count + 1) > 0
    lone = (sizes <= LONE_MAX_CELLS) & ~has_company
    if confirmed is not None:
        lone &= np.bincount(labels[occupied & confirmed], minlength=count + 1) == 0
    lone[0] = False
    return lone[labels]


def thick_free(free: np.ndarray) -> np.ndarray:
    """The free cells that lie in some 2 x 2 block of free cells."""
    block = free[:-1, :-1] & free[1:, :-1] & free[:-1, 1:] & free[1:, 1:]
    thick = np.zeros_like(free)
    thick[:-1, :-1] |= block
    thick[1:, :-1] |= block
    thick[:-1, 1:] |= block
    thick[1:, 1:] |= block
    return thick


def free_rays(free: np.ndarray, occupied: np.ndarray, k: int) -> np.ndarray:
    """Rule 2: the free cells of rays that a wall (``occupied``) cuts off from thick free space."""
    near_wall = ndimage.maximum_filter(occupied, size=2 * k + 1, mode="constant", cval=False)
    thick = thick_free(free)
    clear = free & ~near_wall
    pieces, count = ndimage.label(clear, structure=_EIGHT)
    if count == 0:
        return np.zeros_like(free)
    has_thick = np.bincount(pieces[clear & thick], minlength=count + 1) > 0
    has_thick[0] = True
    cut = clear & ~has_thick[pieces]  # every cell of these is thin
    if not cut.any():
        return cut
    thin = free & ~thick
    rays, ray_count = ndimage.label(thin, structure=_EIGHT)
    reaching = np.zeros(ray_count + 1, dtype=bool)
    reaching[rays[cut]] = True
    reaching[0] = False
    return cut | (reaching[rays] & near_wall)


def clean_classes(
    classes: np.ndarray, resolution_m: float, confirmed: np.ndarray | None = None
) -> tuple[np.ndarray, Cleaning]:
    """``classes`` (int8 rows-down: 1 occupied, 0 free, -1 unknown) with both rules applied,
    and what they removed; ``confirmed`` (bool, same shape): cells rule 1 must keep."""
    k = reach_cells(resolution_m)
    occupied = classes == OCCUPIED
    lone = lone_occupied(occupied, k, confirmed)
    rays = free_rays(classes == FREE, occupied & ~lone, k)
    cleaned = classes.copy()
    cleaned[lone | rays] = UNKNOWN
    return cleaned, Cleaning(lone, rays)


def clean_grid(grid: OccupancyGrid) -> tuple[OccupancyGrid, Cleaning]:
    """The grid the exports write: the removed cells' log-odds set to 0 (unknown, as a cell
    never observed), so that every format (classes, probabilities) agrees; and what went."""
    confirmed = grid.log_odds >= CONFIRMED_FACTOR * grid.occupied_log_odds
    _, cleaning = clean_classes(grid.classes(), grid.resolution_m, confirmed)
    removed = cleaning.removed
    if not removed.any():
        return grid, cleaning
    log_odds = grid.log_odds.copy()
    log_odds[removed] = 0.0
    return replace(grid, log_odds=log_odds), cleaning
