"""Map hygiene's two rules: lone occupied dots and free rays beyond the walls (numpy only).

A scan's stray hit leaves a lone occupied dot that a ROS planner treats as an obstacle,
and a beam that slips between a wall's hits (or reads too long) leaves a line of free
cells, one cell wide, running from the wall out into unknown space. Neither is
something the robot saw consistently. The exports (``backend.export.map_hygiene``) and
the live view (``live_hygiene``) turn both into unknown; the SLAM map itself, scan
matching and the explorer keep them. One length, ``NEAR_WALL_M`` (5 cm, ``k`` cells:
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

Rule 1 needs no labelling: a group of one is alone when its square holds one occupied
cell; a group of two when each of its cells' squares holds exactly two and the other is
an 8-neighbour. Rule 2 is worked out on the thin cells only (a few percent of the free
ones), as a graph: a piece without a thick cell is exactly a group of 8-connected thin,
clear cells none of which touches a clear thick cell (:func:`thin_cells` gives each thin
cell's two flags, :func:`ray_decisions` the groups). ``max_extent`` bounds rule 2 for the
live view: a piece, or a ray's thin group, wider or taller than that many cells stays,
so that a decision never depends on cells farther away than that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEAR_WALL_M = 0.05  # occupied cells closer than this belong to one wall; its zone reaches this far
LONE_MAX_CELLS = 2  # a group of occupied cells this small, alone in its square, is a stray hit
CONFIRMED_FACTOR = 2.0  # ... unless hit this many times as much as the occupied threshold asks

# The four neighbours of a cell that come after it in row-major order (the others are
# found from them): right, and the three of the next row.
_FORWARD = ((0, 1), (1, -1), (1, 0), (1, 1))
_BLOCK_ROWS = np.repeat(np.arange(-1, 2), 3)  # a cell's 3 x 3 block, row by row
_BLOCK_COLS = np.tile(np.arange(-1, 2), 3)
_CENTRE = 4  # the cell itself in the block
_FEW = 64  # lone cells painted one by one up to this many


def reach_cells(resolution_m: float) -> int:
    """``k``: NEAR_WALL_M in cells, at least one."""
    return max(1, round(NEAR_WALL_M / resolution_m))


def square_counts(mask: np.ndarray, k: int) -> np.ndarray:
    """int per cell: how many cells of ``mask`` lie in the (2k+1)² square centred on it
    (cells outside the array count as not in ``mask``)."""
    side = 2 * k + 1
    dtype = np.uint8 if side * side <= 255 else np.uint16 if side * side <= 65535 else np.int64
    h, w = mask.shape
    padded = np.zeros((h + 2 * k, w + 2 * k), dtype=dtype)
    padded[k : k + h, k : k + w] = mask
    return _sums(_sums(padded, side, 0), side, 1)


def dilate(mask: np.ndarray, k: int) -> np.ndarray:
    """The cells with a cell of ``mask`` in their (2k+1)² square (a square maximum filter)."""
    mask = np.asarray(mask, dtype=bool)
    if k == 1:  # shifted copies: fewer steps than runs
        rows = mask.copy()
        rows[1:] |= mask[:-1]
        rows[:-1] |= mask[1:]
        out = rows.copy()
        out[:, 1:] |= rows[:, :-1]
        out[:, :-1] |= rows[:, 1:]
        return out
    h, w = mask.shape
    padded = np.zeros((h + 2 * k, w + 2 * k), dtype=bool)
    padded[k : k + h, k : k + w] = mask
    return _ors(_ors(padded, 2 * k + 1, 0), 2 * k + 1, 1)


def _sums(values: np.ndarray, width: int, axis: int) -> np.ndarray:
    """The sum of each run of ``width`` consecutive cells along ``axis`` (``width - 1`` fewer
    cells there): runs of 1, 2, 4, … cells by doubling, then put together."""
    cut = _rows if axis == 0 else _cols
    n = values.shape[axis] - width + 1
    runs = {1: values}
    size = 1
    while 2 * size <= width:
        run = runs[size]
        runs[2 * size] = run[cut(0, run.shape[axis] - size)] + run[cut(size, run.shape[axis])]
        size *= 2
    out = runs[size][cut(0, n)].copy()
    offset = size
    while offset < width:
        size //= 2
        if offset + size <= width:
            out += runs[size][cut(offset, offset + n)]
            offset += size
    return out


def _ors(values: np.ndarray, width: int, axis: int) -> np.ndarray:
    """Whether any of each run of ``width`` consecutive cells along ``axis`` is set: two
    overlapping runs of the largest power of two that fits, made by doubling."""
    cut = _rows if axis == 0 else _cols
    n = values.shape[axis] - width + 1
    size = 1
    while 2 * size <= width:
        values = values[cut(0, values.shape[axis] - size)] | values[cut(size, values.shape[axis])]
        size *= 2
    if size == width:
        return values[cut(0, n)]
    return values[cut(0, n)] | values[cut(width - size, width - size + n)]


def _rows(start: int, stop: int) -> tuple[slice, ...]:
    return (slice(start, stop),)


def _cols(start: int, stop: int) -> tuple[slice, ...]:
    return (slice(None), slice(start, stop))  # (not a transposed view: much slower there)


def lone_occupied(
    occupied: np.ndarray,
    k: int,
    confirmed: np.ndarray | None = None,
    counts: np.ndarray | None = None,
) -> np.ndarray:
    """Rule 1: the cells of the groups (8-connected) of at most LONE_MAX_CELLS occupied cells
    with no other occupied cell within ``k`` cells of any of theirs, and none ``confirmed``.
    ``counts``: ``square_counts(occupied, k)`` if at hand."""
    occupied = np.asarray(occupied, dtype=bool)
    if counts is None:
        counts = square_counts(occupied, k)
    lone = occupied & (counts == 1)
    if confirmed is not None:
        lone &= ~confirmed
    # A cell whose square holds one other occupied cell is half of a lone pair when the
    # other is an 8-neighbour whose square holds just the two (k >= 1: a square holds the
    # 3 x 3 block): then both are "two in the square", and each sees the other in its block.
    # Such cells are few: they are looked at one by one.
    two = occupied & (counts == 2)
    rows, cols = cells_of(two)
    if rows.size:
        partnered = block_values(two, rows, cols)
        partnered[_CENTRE] = False
        pair = partnered.any(axis=0)
        if confirmed is not None:  # the block holds only the pair's cells: neither confirmed
            pair &= ~block_values(occupied & confirmed, rows, cols).any(axis=0)
        lone[rows[pair], cols[pair]] = True
    return lone


def near_wall(occupied: np.ndarray, lone: np.ndarray, k: int, counts: np.ndarray) -> np.ndarray:
    """The cells within ``k`` cells of an occupied cell that rule 1 keeps, from the counts of
    occupied cells around each (``square_counts(occupied, k)``) and the ``lone`` ones."""
    rows, cols = cells_of(lone)
    if rows.size == 0:
        return counts > 0
    # Lone cells are occupied cells, and usually few: take their squares' share off the counts.
    if rows.size > _FEW:
        return counts > square_counts(lone, k)
    height, width = lone.shape
    around = np.zeros((height + 2 * k, width + 2 * k), dtype=counts.dtype)
    side = 2 * k + 1
    for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
        around[r : r + side, c : c + side] += 1
    return counts > around[k : k + height, k : k + width]


def thick_free(free: np.ndarray) -> np.ndarray:
    """The free cells that lie in some 2 x 2 block of free cells."""
    block = free[:-1, :-1] & free[1:, :-1] & free[:-1, 1:] & free[1:, 1:]
    thick = np.zeros_like(free)
    thick[:-1, :-1] |= block
    thick[1:, :-1] |= block
    thick[:-1, 1:] |= block
    thick[1:, 1:] |= block
    return thick


@dataclass(frozen=True)
class ThinCells:
    """Rule 2's view of the free cells: the thin ones (free, in no 2 x 2 block of free
    cells), row-major, with two flags each."""

    rows: np.ndarray
    cols: np.ndarray
    zone: np.ndarray  # within k cells of an occupied cell (after rule 1): the wall zone
    anchor: np.ndarray  # outside the zone, and an 8-neighbour of a thick cell outside it


def thin_cells(free: np.ndarray, near_wall: np.ndarray) -> ThinCells:
    """The thin free cells and their flags, with the wall zone ``near_wall`` (the cells
    within k of a wall after rule 1). The flags of a cell depend on the cells within k + 2
    of it."""
    thick = thick_free(free)
    rows, cols = cells_of(free & ~thick)
    zone = near_wall[rows, cols]
    anchor = ~zone
    if anchor.any():  # a neighbour thick and outside the zone (the cell itself is thin)
        clear_thick = thick.view(np.uint8) > near_wall.view(np.uint8)
        anchor[anchor] = block_values(clear_thick, rows[anchor], cols[anchor]).any(axis=0)
    return ThinCells(rows, cols, zone, anchor)


@dataclass(frozen=True)
class RayDecisions:
    """Per thin cell, what rule 2 makes of it (see :func:`ray_decisions`)."""

    cut: np.ndarray  # outside the wall zone, in a piece with no thick cell: removed
    reach: np.ndarray  # in the wall zone, 8-connected through thin cells to a cut cell: removed

    @property
    def removed(self) -> np.ndarray:
        return self.cut | self.reach


def ray_decisions(
    rows: np.ndarray,
    cols: np.ndarray,
    zone: np.ndarray,
    anchor: np.ndarray,
    max_extent: int | None = None,
    touched: np.ndarray | None = None,
    old: tuple[np.ndarray, np.ndarray] | None = None,
) -> RayDecisions:
    """Rule 2 on the thin cells ``(rows, cols)`` (distinct) with their flags.

    A *piece* is a group of 8-connected thin cells outside the wall zone; it is cut off
    (its cells removed) when none of them is an ``anchor``. A *thin group* is a group of
    8-connected thin cells, zone or not; its zone cells are removed when it holds a cut
    cell. With ``max_extent``, a piece or a thin group spanning more than that many rows
    or columns stays.

    ``touched`` (bool per cell, with ``old``) decides only the pieces and groups holding a
    touched cell; the others keep ``old = (cut, reach)``. The live view decides again only
    around what changed, on the cells near it: all of them within ``max_extent`` of a
    touched cell, so that every group it decides lies entirely among them or spans more
    than ``max_extent`` either way.
    """
    n = rows.size
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    zone = np.asarray(zone, dtype=bool)
    if n == 0:
        return RayDecisions(np.zeros(0, dtype=bool), np.zeros(0, dtype=bool))
    a, b = neighbour_pairs(rows, cols)
    outside = ~zone
    in_piece = outside[a] & outside[b]
    pieces = components(n, a[in_piece], b[in_piece])
    piece_cut = ~_any_per_root(pieces, np.asarray(anchor, dtype=bool) & outside, n)
    cut = outside & piece_cut[pieces]
    if max_extent is not None and cut.any():
        piece_cut &= _extents(pieces, rows, cols, n, cut) <= max_extent
        cut = outside & piece_cut[pieces]
    if touched is not None and old is not None:
        cut = np.where(_any_per_root(pieces, touched, n)[pieces], cut, old[0])
    if not cut.any() and (old is None or not old[1].any()):
        return RayDecisions(cut, np.zeros(n, dtype=bool))
    groups = components(n, a, b, pieces.copy())  # the pieces joined through the zone
    group_reach = _any_per_root(groups, cut, n)
    reach = zone & group_reach[groups]
    if max_extent is not None and reach.any():
        group_reach &= _extents(groups, rows, cols, n, group_reach[groups]) <= max_extent
        reach = zone & group_reach[groups]
    if touched is not None and old is not None:
        reach = np.where(_any_per_root(groups, touched, n)[groups], reach, old[1])
    return RayDecisions(cut, reach)


def free_rays(
    free: np.ndarray, occupied: np.ndarray, k: int, max_extent: int | None = None
) -> np.ndarray:
    """Rule 2: the free cells of rays that a wall (``occupied``) cuts off from thick free space."""
    thin = thin_cells(np.asarray(free, dtype=bool), dilate(occupied, k))
    decisions = ray_decisions(thin.rows, thin.cols, thin.zone, thin.anchor, max_extent)
    out = np.zeros(np.shape(free), dtype=bool)
    out[thin.rows, thin.cols] = decisions.removed
    return out


# ------------------------------------------------------------------ cell helpers


def cells_of(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero`` of a 2-D mask, row-major (through the flat indices: many times faster)."""
    flat = np.flatnonzero(mask)
    return np.divmod(flat, mask.shape[1])


def block_values(values: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``(9, n)``: ``values`` over the 3 x 3 block around each cell (rows of _BLOCK's order),
    false (zero) outside the array."""
    height, width = values.shape
    padded = np.zeros((height + 2, width + 2), dtype=values.dtype)
    padded[1:-1, 1:-1] = values
    offsets = _BLOCK_ROWS * (width + 2) + _BLOCK_COLS
    return padded.reshape(-1)[((rows + 1) * (width + 2) + cols + 1)[None, :] + offsets[:, None]]


# ------------------------------------------------------------------ graph helpers


def components(
    count: int, a: np.ndarray, b: np.ndarray, parent: np.ndarray | None = None
) -> np.ndarray:
    """Per node of ``count``, the smallest node of its connected component (edges a[i] to
    b[i]); ``parent``: components found before (each node's smallest), to join further.

    Union-find in whole arrays: each round hooks every root to the smallest root an edge
    joins it to, then flattens the trees; a handful of rounds on the graphs here."""
    if parent is None:
        parent = np.arange(count)
    while a.size:
        ra, rb = parent[a], parent[b]
        apart = ra != rb
        if not apart.any():
            break
        a, b, ra, rb = a[apart], b[apart], ra[apart], rb[apart]
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:  # flatten: two jumps per check
            grand = parent[parent[parent]]
            if (grand == parent).all():
                break
            parent = grand
    return parent


def neighbour_pairs(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (a, b) of the pairs of cells that are 8-neighbours, each pair once."""
    n = rows.size
    r0, c0 = int(rows.min()), int(cols.min())
    height = int(rows.max()) - r0 + 2  # a row of slack below, a column each side
    width = int(cols.max()) - c0 + 3
    if height * width > 64 * n + (1 << 20):  # spread thin: sort instead of a grid
        return _sorted_neighbour_pairs(rows, cols)
    at = np.full((height, width), -1, dtype=np.int32)
    rr, cc = rows - r0, cols - (c0 - 1)
    at[rr, cc] = np.arange(n, dtype=np.int32)
    firsts, seconds = [], []
    for dr, dc in _FORWARD:
        other = at[rr + dr, cc + dc]
        found = np.flatnonzero(other >= 0)
        firsts.append(found)
        seconds.append(other[found])
    return np.concatenate(firsts), np.concatenate(seconds).astype(np.int64)


def _sorted_neighbour_pairs(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`neighbour_pairs` by sorting the cells' keys."""
    width = int(cols.max() - cols.min()) + 3  # a column of slack each side: no wrap-around
    keys = (rows - rows.min()) * width + (cols - cols.min() + 1)
    order = np.argsort(keys, kind="stable")
    ordered = keys[order]
    firsts, seconds = [], []
    for dr, dc in _FORWARD:
        target = ordered + (dr * width + dc)
        at = np.searchsorted(ordered, target)
        found = at < ordered.size
        found[found] = ordered[at[found]] == target[found]
        firsts.append(order[found])
        seconds.append(order[at[found]])
    return np.concatenate(firsts), np.concatenate(seconds)


def _any_per_root(roots: np.ndarray, flag: np.ndarray, count: int) -> np.ndarray:
    """Per node id (as a root): whether any node of that root has ``flag``."""
    out = np.zeros(count, dtype=bool)
    out[roots[flag]] = True
    return out


def _extents(
    roots: np.ndarray, rows: np.ndarray, cols: np.ndarray, count: int, among: np.ndarray
) -> np.ndarray:
    """Per root of the nodes ``among`` (a mask): the rows or columns its component spans,
    whichever is more (0 for the other nodes)."""
    roots = roots[among]
    order = np.argsort(roots, kind="stable")
    ordered = roots[order]
    starts = np.flatnonzero(np.concatenate(([True], ordered[1:] != ordered[:-1])))
    spans = [
        np.maximum.reduceat(v, starts) - np.minimum.reduceat(v, starts)
        for v in (rows[among][order], cols[among][order])
    ]
    out = np.zeros(count, dtype=np.int64)
    out[ordered[starts]] = np.maximum(spans[0], spans[1]) + 1
    return out
