"""The likelihood field's window (``likelihood_field``): the nearest obstacle around end points.

For every particle ``i`` and beam ``b``, the end point ``(u, v)`` (in cells) is looked up in
map ``map_ids[i]``: among the ``(2w + 1)²`` cells around the end point's cell, those at or
above ``threshold`` are obstacles, and the squared distance (in cells, float32) from the end
point to the nearest one's centre is returned; ``inf`` where the window has none.
"""

from __future__ import annotations

import numpy as np

from backend.slam.kernels._jit import kernel
from backend.slam.kernels.tiles import cell


def nearest_obstacle_d2_numpy(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    window: int,
    threshold: float,
) -> np.ndarray:
    """``(N, B)`` float32 for end points ``u``, ``v`` ``(N, B)`` of maps ``map_ids`` ``(N,)``."""
    from backend.slam.kernels.tiles import lookup_numpy

    ix, iy = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    offsets = np.arange(-window, window + 1)
    dx = np.repeat(offsets, offsets.size)
    dy = np.tile(offsets, offsets.size)
    wx, wy = ix[..., None] + dx, iy[..., None] + dy  # (N, B, K): every window cell
    ids = np.broadcast_to(np.asarray(map_ids, dtype=np.int64)[:, None, None], wx.shape)
    level = lookup_numpy(index, pool, tx0, ty0, shift, ids.ravel(), wx.ravel(), wy.ravel())
    # Float32: half the memory traffic, and a hundredth of a cell is plenty.
    fu = (u - ix - 0.5).astype(np.float32)[..., None] - dx.astype(np.float32)
    fv = (v - iy - 0.5).astype(np.float32)[..., None] - dy.astype(np.float32)
    d2 = fu * fu
    d2 += fv * fv
    d2[level.reshape(wx.shape) < threshold] = np.inf
    return d2.min(axis=-1)


@kernel
def nearest_obstacle_d2(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    window: int,
    threshold: float,
) -> np.ndarray:
    """:func:`nearest_obstacle_d2_numpy`, compiled (the same float32 arithmetic). A window
    that lies inside one tile (most do) reads that tile directly."""
    n, beams = u.shape
    side = index.shape[1]
    mask = (1 << shift) - 1
    out = np.empty((n, beams), dtype=np.float32)
    level_min = np.float32(threshold)
    for i in range(n):
        m = map_ids[i]
        for b in range(beams):
            ix = int(np.floor(u[i, b]))
            iy = int(np.floor(v[i, b]))
            fu = np.float32(u[i, b] - np.float64(ix) - 0.5)
            fv = np.float32(v[i, b] - np.float64(iy) - 0.5)
            best = np.float32(np.inf)
            tx, ty = (ix - window) >> shift, (iy - window) >> shift
            if tx == (ix + window) >> shift and ty == (iy + window) >> shift:
                c, r = tx - tx0, ty - ty0
                inside = c >= 0 and r >= 0 and c < side and r < side
                slot = index[m, r, c] if inside else 0
                if slot == 0 and level_min > 0:
                    out[i, b] = best  # the unknown tile holds no obstacle
                    continue
                tile = pool[slot]
                cx, cy = ix & mask, iy & mask
                for dy in range(-window, window + 1):
                    dv = fv - np.float32(dy)
                    dv2 = dv * dv
                    for dx in range(-window, window + 1):
                        if tile[cy + dy, cx + dx] < level_min:
                            continue
                        du = fu - np.float32(dx)
                        d2 = du * du + dv2
                        if d2 < best:
                            best = d2
            else:
                for dy in range(-window, window + 1):
                    dv = fv - np.float32(dy)
                    dv2 = dv * dv
                    for dx in range(-window, window + 1):
                        if cell(index, pool, tx0, ty0, shift, m, ix + dx, iy + dy) < level_min:
                            continue
                        du = fu - np.float32(dx)
                        d2 = du * du + dv2
                        if d2 < best:
                            best = d2
            out[i, b] = best
    return out


def warm_up() -> None:
    index = np.zeros((1, 1, 1), dtype=np.int32)
    pool = np.zeros((2, 2, 2), dtype=np.float32)
    ends = np.zeros((1, 1))
    nearest_obstacle_d2(index, pool, 0, 0, 1, np.zeros(1, dtype=np.int64), ends, ends, 1, 0.5)
