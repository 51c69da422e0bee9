"""The likelihood field's window (``likelihood_field``): the nearest obstacle around end points.

For every particle ``i`` and beam ``b``, the end point ``(u, v)`` (in cells) is looked up in
map ``map_ids[i]``: among the ``(2w + 1)²`` cells around the end point's cell, those at or
above ``threshold`` are obstacles, and the squared distance (in cells, float32) from the end
point to the nearest one's centre is returned; ``inf`` where the window has none.
``beam_nearest_d2`` does the same at the end points of beams from poses, which it works out
on the way (the likelihood field's every call: no arrays of end points in between).
"""

from __future__ import annotations

import math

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
    """:func:`nearest_obstacle_d2_numpy`, compiled (the same float32 arithmetic)."""
    n, beams = u.shape
    out = np.empty((n, beams), dtype=np.float32)
    for i in range(n):
        for b in range(beams):
            out[i, b] = _nearest_d2(
                index, pool, tx0, ty0, shift, map_ids[i], u[i, b], v[i, b], window, threshold
            )
    return out


def beam_nearest_d2_numpy(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    poses: np.ndarray,
    offset_x: float,
    offset_y: float,
    ranges: np.ndarray,
    angles: np.ndarray,
    resolution_m: float,
    window: int,
    threshold: float,
) -> np.ndarray:
    """:func:`nearest_obstacle_d2_numpy` at the end points of beams ``ranges``, ``angles``
    ``(B,)`` from ``poses`` ``(N, 3)`` (``kernels.beams.endpoints_numpy``), in cells."""
    from backend.slam.kernels.beams import endpoints_numpy

    ex, ey = endpoints_numpy(poses, offset_x, offset_y, ranges, angles)
    return nearest_obstacle_d2_numpy(
        index, pool, tx0, ty0, shift, map_ids, ex / resolution_m, ey / resolution_m,
        window, threshold,
    )  # fmt: skip


@kernel
def beam_nearest_d2(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    map_ids: np.ndarray,
    poses: np.ndarray,
    offset_x: float,
    offset_y: float,
    ranges: np.ndarray,
    angles: np.ndarray,
    resolution_m: float,
    window: int,
    threshold: float,
) -> np.ndarray:
    """:func:`beam_nearest_d2_numpy`, compiled: each end point is worked out where it is
    looked up (the same arithmetic as ``kernels.beams.endpoints``), with no ``(N, B)``
    arrays of end points in between."""
    n, beams = poses.shape[0], angles.size
    out = np.empty((n, beams), dtype=np.float32)
    for i in range(n):
        theta = poses[i, 2]
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        sx = poses[i, 0] + cos_t * offset_x - sin_t * offset_y
        sy = poses[i, 1] + sin_t * offset_x + cos_t * offset_y
        for b in range(beams):
            beam = theta + angles[b]
            u = (sx + ranges[b] * math.cos(beam)) / resolution_m
            v = (sy + ranges[b] * math.sin(beam)) / resolution_m
            out[i, b] = _nearest_d2(
                index, pool, tx0, ty0, shift, map_ids[i], u, v, window, threshold
            )
    return out


@kernel
def _nearest_d2(
    index: np.ndarray,
    pool: np.ndarray,
    tx0: int,
    ty0: int,
    shift: int,
    m: int,
    u: float,
    v: float,
    window: int,
    threshold: float,
) -> np.float32:
    """One end point's squared distance (cells, float32) to the nearest obstacle of map
    ``m`` in the window. A window that lies inside one tile (most do) reads that tile
    directly."""
    side = index.shape[1]
    mask = (1 << shift) - 1
    level_min = np.float32(threshold)
    ix = int(np.floor(u))
    iy = int(np.floor(v))
    fu = np.float32(u - np.float64(ix) - 0.5)
    fv = np.float32(v - np.float64(iy) - 0.5)
    best = np.float32(np.inf)
    tx, ty = (ix - window) >> shift, (iy - window) >> shift
    if tx == (ix + window) >> shift and ty == (iy + window) >> shift:
        c, r = tx - tx0, ty - ty0
        inside = c >= 0 and r >= 0 and c < side and r < side
        slot = index[m, r, c] if inside else 0
        if slot == 0 and level_min > 0:
            return best  # the unknown tile holds no obstacle
        tile = pool[slot]
        cx, cy = ix & mask, iy & mask
        for dy in range(-window, window + 1):
            dv = fv - np.float32(dy)
            dv2 = dv * dv
            row = np.uint64(cy + dy)  # inside the tile: unsigned, no negative-index wrap
            for dx in range(-window, window + 1):
                du = fu - np.float32(dx)
                d2 = du * du + dv2
                # No branch on the cell (which the CPU cannot guess): a minimum either way.
                best = min(best, d2 if tile[row, np.uint64(cx + dx)] >= level_min else best)
        return best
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
    return best


def warm_up() -> None:
    index = np.zeros((1, 1, 1), dtype=np.int32)
    pool = np.zeros((2, 2, 2), dtype=np.float32)
    ends = np.zeros((1, 1))
    ids = np.zeros(1, dtype=np.int64)
    nearest_obstacle_d2(index, pool, 0, 0, 1, ids, ends, ends, 1, 0.5)
    beams = np.ones(1)
    beam_nearest_d2(
        index, pool, 0, 0, 1, ids, np.zeros((1, 3)), 0.0, 0.0, beams, beams, 0.01, 1, 0.5
    )
