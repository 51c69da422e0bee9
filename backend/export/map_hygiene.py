"""Map hygiene for the exports: lone occupied dots and free rays beyond the walls become unknown.

The rules are ``backend.slam.map_hygiene``'s, shared with the live view (which applies them
to what the viewers are sent, ``backend.slam.live_hygiene``); here they clean every file of
``map_files``, on the mapper's classes (occupied from ``occupied_log_odds``, free from
``free_log_odds``), with rule 2 unbounded. The SLAM map itself and the explorer keep
both. In short, with ``k`` = 5 cm in cells (at least one):

1. **Lone occupied cells.** An 8-connected group of at most two occupied cells with no
   other occupied cell within ``k`` cells is removed, unless one of its cells is
   confirmed (log-odds at least twice the occupied threshold). Walls stay even where
   their hits are sparse (the simulated IR's walls at 1 cm are dotted lines).
2. **Free rays beyond the walls.** Free cells farther than ``k`` cells from every wall
   fall into pieces; a piece without a single thick free cell (one in a 2 x 2 block of
   free cells) is a ray beyond a wall, and goes with its thin stretch through the wall
   zone. Rays into unexplored space through an opening stay, as does thick free space.

Both rules only remove cells, and what they leave is left alone by a second pass (the
exports clean a grid more than once; the grid ``map_files.grid_from_matrix`` rebuilds from
a cleaned ``map.npy`` has every occupied cell confirmed, so its quads tree holds exactly
the matrix's cells). numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from backend.slam.grid_map import OccupancyGrid
from backend.slam.map_hygiene import (
    CONFIRMED_FACTOR,
    LONE_MAX_CELLS,
    NEAR_WALL_M,
    free_rays,
    lone_occupied,
    reach_cells,
    square_counts,
    thick_free,
)

__all__ = [
    "CONFIRMED_FACTOR",
    "FREE",
    "LONE_MAX_CELLS",
    "NEAR_WALL_M",
    "OCCUPIED",
    "UNKNOWN",
    "Cleaning",
    "clean_classes",
    "clean_grid",
    "free_rays",
    "lone_occupied",
    "reach_cells",
    "square_counts",
    "thick_free",
]

FREE, OCCUPIED, UNKNOWN = 0, 1, -1  # OccupancyGrid.classes()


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
