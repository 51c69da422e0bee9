"""Exact ray traversal (``occupancy_mapping.traverse_cells``): every cell a segment crosses.

Segments run from ``(u0, v0)`` to ``(u1, v1)``, in cells. A segment enters a new cell at
each grid line it crosses, at the parameter ``t = (line - start) / delta`` in ``(0, 1]``;
the crossings of the x and the y lines, in ascending ``t``, cut ``[0, 1]`` into intervals,
and the cell of each non-empty interval's midpoint is the cell crossed there (so a corner
touched in a single point is not a cell of the ray). Returned: ``(segment, ix, iy)``, flat,
ordered by segment and along each one from its start.
"""

from __future__ import annotations

import numpy as np

from backend.slam.kernels._jit import kernel
from backend.slam.kernels.tiles import cell


def traverse_cells_numpy(
    u0: np.ndarray, v0: np.ndarray, u1: np.ndarray, v1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All crossings of all segments at once (padded to the longest), sorted along each."""
    du, dv = u1 - u0, v1 - v0
    crossings = []
    for start, delta, end in ((u0, du, u1), (v0, dv, v1)):
        lo = np.minimum(np.floor(start), np.floor(end))
        count = np.abs(np.floor(end) - np.floor(start)).astype(np.int64)
        width = int(count.max(initial=0))
        k = np.arange(width)
        lines = lo[:, None] + 1.0 + k[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (lines - start[:, None]) / delta[:, None]
        crossings.append(np.where(k[None, :] < count[:, None], t, 2.0))
    t_sorted = np.sort(np.concatenate(crossings, axis=1), axis=1)
    n = len(u0)
    starts = np.minimum(np.concatenate([np.zeros((n, 1)), t_sorted], axis=1), 1.0)
    ends = np.minimum(np.concatenate([t_sorted, np.ones((n, 1))], axis=1), 1.0)
    segment, column = np.nonzero(ends > starts)
    t_mid = 0.5 * (starts[segment, column] + ends[segment, column])
    ix = np.floor(u0[segment] + t_mid * du[segment]).astype(np.int64)
    iy = np.floor(v0[segment] + t_mid * dv[segment]).astype(np.int64)
    return segment, ix, iy


@kernel
def traverse_cells(
    u0: np.ndarray, v0: np.ndarray, u1: np.ndarray, v1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`traverse_cells_numpy`, compiled: the two sorted lists of crossings of each
    segment are merged as they are made (the same ``t`` values, so the same cells)."""
    n = u0.size
    total = 0
    for i in range(n):
        total += abs(np.floor(u1[i]) - np.floor(u0[i])) + abs(np.floor(v1[i]) - np.floor(v0[i]))
        total += 1
    segment = np.empty(int(total), dtype=np.int64)
    ix = np.empty(int(total), dtype=np.int64)
    iy = np.empty(int(total), dtype=np.int64)
    out = 0
    for i in range(n):
        du, dv = u1[i] - u0[i], v1[i] - v0[i]
        lo_u = min(np.floor(u0[i]), np.floor(u1[i]))
        lo_v = min(np.floor(v0[i]), np.floor(v1[i]))
        count_u = int(abs(np.floor(u1[i]) - np.floor(u0[i])))
        count_v = int(abs(np.floor(v1[i]) - np.floor(v0[i])))
        a = 0  # crossings of x lines taken so far
        b = 0
        t_prev = 0.0
        for _ in range(count_u + count_v + 1):
            # The next crossing of each kind, in ascending t (descending lines when delta < 0).
            tu, tv = 2.0, 2.0
            if a < count_u:
                k = a if du > 0 else count_u - 1 - a
                tu = ((lo_u + 1.0) + k - u0[i]) / du
            if b < count_v:
                k = b if dv > 0 else count_v - 1 - b
                tv = ((lo_v + 1.0) + k - v0[i]) / dv
            if a == count_u and b == count_v:
                t = 1.0
            elif tu <= tv:
                t = tu
                a += 1
            else:
                t = tv
                b += 1
            start, end = min(t_prev, 1.0), min(t, 1.0)
            if end > start:
                t_mid = 0.5 * (start + end)
                segment[out] = i
                ix[out] = np.int64(np.floor(u0[i] + t_mid * du))
                iy[out] = np.int64(np.floor(v0[i] + t_mid * dv))
                out += 1
            t_prev = t
    return segment[:out], ix[:out], iy[:out]


def free_of_rays_numpy(
    seg: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
    clears: np.ndarray,
    level: np.ndarray,
    ray_count: int,
    blocking: float,
    guard_cells: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The distinct cells ``(ix, iy)`` (ascending by ix, then iy) that rays clear: cells
    ``clears`` of the traversal (``seg`` ascending) of rays that went through no wall, a cell
    whose evidence ``level`` (float32, per cell; empty: none checked) is at or above
    ``blocking`` before the last ``guard_cells`` of the ray."""
    keep = clears.copy()
    if level.size:
        cells_per_ray = np.bincount(seg, minlength=ray_count)
        first_cell = np.cumsum(cells_per_ray) - cells_per_ray  # where each ray's cells begin
        from_end = cells_per_ray[seg] - 1 - (np.arange(seg.size) - first_cell[seg])
        wall = (level >= np.float32(blocking)) & (from_end > guard_cells)
        blocked = np.zeros(ray_count, dtype=bool)
        blocked[seg[wall]] = True
        keep &= ~blocked[seg]
    bias = 1 << 20
    key = np.unique(((ix[keep] + bias) << 21) | (iy[keep] + bias))
    return (key >> 21) - bias, (key & ((1 << 21) - 1)) - bias


@kernel
def free_of_rays(
    seg: np.ndarray,
    ix: np.ndarray,
    iy: np.ndarray,
    clears: np.ndarray,
    level: np.ndarray,
    ray_count: int,
    blocking: float,
    guard_cells: int,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`free_of_rays_numpy`, compiled. The cells kept are made distinct on a bitmap of
    their bounding box (in key order as it is read out), or, for a box much larger than the
    cells (long laser rays), by sorting."""
    blocked = np.zeros(ray_count, dtype=np.bool_)
    if level.size:
        wall_level = np.float32(blocking)
        start = 0
        while start < seg.size:  # one ray at a time: its cells are seg[start:end]
            end = start
            while end < seg.size and seg[end] == seg[start]:
                end += 1
            for k in range(start, end):
                if level[k] >= wall_level and end - 1 - k > guard_cells:
                    blocked[seg[start]] = True
                    break
            start = end
    keep = np.empty(seg.size, dtype=np.bool_)
    count = 0
    x_lo, x_hi, y_lo, y_hi = 0, -1, 0, -1
    for k in range(seg.size):
        keep[k] = clears[k] and not blocked[seg[k]]
        if keep[k]:
            if count == 0:
                x_lo, x_hi, y_lo, y_hi = ix[k], ix[k], iy[k], iy[k]
            x_lo, x_hi = min(x_lo, ix[k]), max(x_hi, ix[k])
            y_lo, y_hi = min(y_lo, iy[k]), max(y_hi, iy[k])
            count += 1
    height = y_hi - y_lo + 1
    box = (x_hi - x_lo + 1) * height
    if box > 8 * count + 4096:
        return _sorted_unique_cells(ix, iy, keep, count)
    seen = np.zeros(box, dtype=np.bool_)
    unique = 0
    for k in range(seg.size):
        if keep[k]:
            at = (ix[k] - x_lo) * height + (iy[k] - y_lo)
            if not seen[at]:
                seen[at] = True
                unique += 1
    cx = np.empty(unique, dtype=np.int64)
    cy = np.empty(unique, dtype=np.int64)
    j = 0
    for at in range(box):  # ascending ix, then iy
        if seen[at]:
            cx[j], cy[j] = x_lo + at // height, y_lo + at % height
            j += 1
    return cx, cy


@kernel
def _sorted_unique_cells(
    ix: np.ndarray, iy: np.ndarray, keep: np.ndarray, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """The distinct cells ``keep`` (``count`` of them), ascending by ix, then iy, by sorting
    one packed key per cell."""
    bias = 1 << 20
    keys = np.empty(count, dtype=np.int64)
    c = 0
    for k in range(ix.size):
        if keep[k]:
            keys[c] = ((ix[k] + bias) << 21) | (iy[k] + bias)
            c += 1
    keys.sort()
    unique = 0
    for k in range(count):
        if k == 0 or keys[k] != keys[k - 1]:
            keys[unique] = keys[k]
            unique += 1
    mask = (1 << 21) - 1
    cx = np.empty(unique, dtype=np.int64)
    cy = np.empty(unique, dtype=np.int64)
    for k in range(unique):
        cx[k] = (keys[k] >> 21) - bias
        cy[k] = (keys[k] & mask) - bias
    return cx, cy


def cleared_cells_numpy(
    u0: np.ndarray,
    v0: np.ndarray,
    u1: np.ndarray,
    v1: np.ndarray,
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_id: int,
    check: bool,
    blocking: float,
    guard_cells: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The distinct cells that rays ``(u0, v0) → (u1, v1)`` (in cells) clear: every cell each
    one passes through but its end cell, unless the ray went through a wall of map ``map_id``
    of the tile maps ``index, pool, …`` (``check``; see :func:`free_of_rays_numpy`)."""
    from backend.slam.kernels.tiles import lookup_numpy

    seg, ix, iy = traverse_cells_numpy(u0, v0, u1, v1)
    end_ix = np.floor(u1).astype(np.int64)
    end_iy = np.floor(v1).astype(np.int64)
    clears = ~((ix == end_ix[seg]) & (iy == end_iy[seg]))
    level = np.zeros(0, dtype=np.float32)
    if check:
        ids = np.full(ix.size, map_id, dtype=np.int64)
        level = lookup_numpy(index, pool, tx0, ty0, shift, ids, ix, iy)
    return free_of_rays_numpy(seg, ix, iy, clears, level, u0.size, blocking, guard_cells)


@kernel
def cleared_cells(
    u0: np.ndarray,
    v0: np.ndarray,
    u1: np.ndarray,
    v1: np.ndarray,
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_id: int,
    check: bool,
    blocking: float,
    guard_cells: int,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cleared_cells_numpy`, compiled: the traversal, the evidence along it and the
    cells kept, with no arrays handed back in between."""
    seg, ix, iy = traverse_cells(u0, v0, u1, v1)
    clears = np.empty(seg.size, dtype=np.bool_)
    level = np.empty(seg.size if check else 0, dtype=pool.dtype)
    for k in range(seg.size):
        ray = seg[k]
        clears[k] = not (ix[k] == np.floor(u1[ray]) and iy[k] == np.floor(v1[ray]))
        if check:
            level[k] = cell(index, pool, tx0, ty0, shift, map_id, ix[k], iy[k])
    return free_of_rays(seg, ix, iy, clears, level, u0.size, blocking, guard_cells)


def warm_up() -> None:
    ends = np.zeros(1)
    seg, ix, iy = traverse_cells(ends, ends, ends + 2.5, ends + 1.5)
    clears = np.ones(seg.size, dtype=np.bool_)
    free_of_rays(seg, ix, iy, clears, np.zeros(seg.size, dtype=np.float32), 1, 2.5, 2)
    free_of_rays(seg, ix, iy, clears, np.zeros(0, dtype=np.float32), 1, 2.5, 2)
    index, pool = np.zeros((1, 1, 1), dtype=np.int32), np.zeros((1, 2, 2), dtype=np.float32)
    cleared_cells(ends, ends, ends + 2.5, ends + 1.5, index, pool, 0, 0, 1, 0, True, 2.5, 2)
