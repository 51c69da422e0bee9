"""Cells of the copy-on-write tile maps (``tile_map``), read and written in compiled loops.

A map is an index ``(maps, side, side)`` of pool slots over the root square whose lower-left
tile is ``(tx0, ty0)``; slot 0 is the all-zero unknown tile, and so is everything outside
the root. Cell ``(ix, iy)`` of map ``m`` is ``pool[index[m, ty - ty0, tx - tx0], iy & mask,
ix & mask]`` with ``tx = ix >> shift``, ``ty = iy >> shift`` (``2 ** shift`` cells a side).
"""

from __future__ import annotations

import numpy as np

from backend.slam.kernels._jit import kernel

# ------------------------------------------------------------------ reading


def lookup_numpy(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
) -> np.ndarray:
    """Log-odds of cells ``(ix[k], iy[k])`` of maps ``map_ids[k]`` (flat int64 arrays)."""
    side = index.shape[1]
    mask = (1 << shift) - 1
    c, r = (ix >> shift) - tx0, (iy >> shift) - ty0
    inside = (c >= 0) & (c < side) & (r >= 0) & (r < side)
    slots = index[map_ids, np.clip(r, 0, side - 1), np.clip(c, 0, side - 1)] * inside
    return pool[slots, iy & mask, ix & mask]


@kernel
def lookup(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
) -> np.ndarray:
    """:func:`lookup_numpy`, compiled."""
    out = np.empty(ix.size, dtype=pool.dtype)
    for k in range(ix.size):
        out[k] = cell(index, pool, tx0, ty0, shift, map_ids[k], ix[k], iy[k])
    return out


@kernel
def cell(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_id: int,
    ix: int,
    iy: int,
) -> float:
    """One cell's log-odds (for other kernels; inlined where they call it)."""
    side = index.shape[1]
    mask = (1 << shift) - 1
    c = (ix >> shift) - tx0
    r = (iy >> shift) - ty0
    if c < 0 or r < 0 or c >= side or r >= side:
        return pool[0, 0, 0]
    return pool[index[map_id, r, c], iy & mask, ix & mask]


# ------------------------------------------------------------------ writing
# ``TiledMaps.add`` runs these in turn; ``TiledMaps.add_numpy`` is the numpy version.


@kernel
def tile_box(ix: np.ndarray, iy: np.ndarray, shift: int) -> tuple[int, int, int, int]:
    """``(tx_min, ty_min, tx_max, ty_max)``: the tiles that cells ``(ix, iy)`` (at least one)
    fall in, as a box (``ix.min() >> shift`` …, in one pass)."""
    x_lo, x_hi, y_lo, y_hi = ix[0], ix[0], iy[0], iy[0]
    for k in range(1, ix.size):
        x_lo, x_hi = min(x_lo, ix[k]), max(x_hi, ix[k])
        y_lo, y_hi = min(y_lo, iy[k]), max(y_hi, iy[k])
    return x_lo >> shift, y_lo >> shift, x_hi >> shift, y_hi >> shift


@kernel
def assign_slots(
    index: np.ndarray,
    refcount: np.ndarray,
    pool: np.ndarray,
    free_slots: np.ndarray,
    free_count: int,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
    cell_slots: np.ndarray,
    start: int,
    differ: np.ndarray,
) -> tuple[int, int]:
    """Copy-on-write: the pool slot each cell ``k ≥ start`` is written into, in ``cell_slots``.

    A cell whose tile the writing map shares (reference count above one), or has not got
    (the unknown slot 0), first gets a copy of that tile in a slot popped from the free
    stack ``free_slots[:free_count]``; the map's index then points there, so the next
    cells of that tile find it their own. The root must contain every cell. Returns
    ``(cells done, free_count)``: fewer than all when the free stack ran out (the caller
    grows the pool and calls again from there). With more than one map, every tile
    written is marked in ``differ`` (root-relative ``[row, column]``): there the maps may
    now hold different tiles.
    """
    several = index.shape[0] > 1
    for k in range(start, ix.size):
        m = map_ids[k]
        r = (iy[k] >> shift) - ty0
        c = (ix[k] >> shift) - tx0
        if several:
            differ[r, c] = True
        slot = index[m, r, c]
        if slot == 0 or refcount[slot] > 1:
            if free_count == 0:
                return k, free_count
            free_count -= 1
            new = free_slots[free_count]
            for y in range(pool.shape[1]):  # (explicit loops compile much faster than a slice copy)
                for x in range(pool.shape[2]):
                    pool[new, y, x] = pool[slot, y, x]
            refcount[new] = 1
            if slot != 0:
                refcount[slot] -= 1  # still ≥ 1: another map holds it
            index[m, r, c] = new
            slot = new
        cell_slots[k] = slot
    return ix.size, free_count


@kernel
def add_to_cells(
    pool: np.ndarray,
    version: np.ndarray,
    shift: int,
    cell_slots: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
    delta: np.ndarray,
    low: float,
    high: float,
) -> None:
    """Add ``delta[k]`` to each cell (in float32; repeated cells add up), then clamp every
    written cell to ``[low, high]``, and bump the version of every written tile once."""
    mask = (1 << shift) - 1
    for k in range(ix.size):
        pool[cell_slots[k], iy[k] & mask, ix[k] & mask] += delta[k]
    lo, hi = np.float32(low), np.float32(high)
    for k in range(ix.size):
        value = pool[cell_slots[k], iy[k] & mask, ix[k] & mask]
        pool[cell_slots[k], iy[k] & mask, ix[k] & mask] = min(max(value, lo), hi)
    bumped = np.zeros(version.size, dtype=np.bool_)
    for k in range(ix.size):
        if not bumped[cell_slots[k]]:
            bumped[cell_slots[k]] = True
            version[cell_slots[k]] += 1


# --------------------------------------------------------------- resampling


@kernel
def reorder_tiles(
    index: np.ndarray,
    refcount: np.ndarray,
    differ: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    parents: np.ndarray,
) -> np.ndarray:
    """Map ``i`` takes map ``parents[i]``'s slot at each tile ``(rows[k], cols[k])`` (root-
    relative) of the index; reference counts follow, and a tile where every map now holds
    the same slot is no longer marked in ``differ``. Returns the slots no map references
    any more (for the free stack, which sorts them). ``TiledMaps.reorder_numpy`` is the
    numpy version.

    Map by map, so that each pass reads one map's table where it was written (a slot sits
    at one tile only, so the tiles may be taken in any order)."""
    maps, tiles = index.shape[0], rows.size
    before = np.empty((maps, tiles), dtype=index.dtype)
    for i in range(maps):
        for k in range(tiles):
            before[i, k] = index[i, rows[k], cols[k]]
    for i in range(maps):
        parent = parents[i]
        for k in range(tiles):
            slot = before[parent, k]
            index[i, rows[k], cols[k]] = slot
            if slot != 0:
                refcount[slot] += 1
    released = np.empty(maps * tiles, dtype=np.int64)
    count = 0
    for i in range(maps):  # after the increments: a slot that stays is never released
        for k in range(tiles):
            slot = before[i, k]
            if slot != 0:
                refcount[slot] -= 1
                if refcount[slot] == 0:
                    released[count] = slot
                    count += 1
    first = before[parents[0]]
    for k in range(tiles):
        same = True
        for i in range(1, maps):
            if before[parents[i], k] != first[k]:
                same = False
                break
        if same:
            differ[rows[k], cols[k]] = False
    return released[:count]


def warm_up() -> None:
    index = np.zeros((1, 1, 1), dtype=np.int32)
    pool = np.zeros((2, 2, 2), dtype=np.float32)
    cells = np.zeros(1, dtype=np.int64)
    lookup(index, pool, 0, 0, 1, cells, cells, cells)
    refcount, version = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)
    free = np.ones(1, dtype=np.int64)
    slots = np.zeros(1, dtype=np.int64)
    differ = np.zeros((1, 1), dtype=np.bool_)
    tile_box(cells, cells, 1)
    assign_slots(index, refcount, pool, free, 1, 0, 0, 1, cells, cells, cells, slots, 0, differ)
    add_to_cells(pool, version, 1, slots, cells, cells, np.ones(1, dtype=np.float32), 0.0, 1.0)
    reorder_tiles(index, refcount, differ, cells, cells, cells)
