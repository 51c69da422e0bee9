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


def warm_up() -> None:
    ends = np.zeros(1)
    traverse_cells(ends, ends, ends + 2.5, ends + 1.5)
