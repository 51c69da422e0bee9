"""Beam geometry for many poses at once (``geometry.beam_endpoints``), the cells the beams
end in, each once (``occupancy_mapping.integrate_hits``), and the rays of a scan that clear
space (``occupancy_mapping.free_rays``).

End points: beam ``b`` of range ``ranges[b]`` at angle ``angles[b]`` (robot frame) from pose
``i`` ``(x, y, theta)`` ends at ``sensor_i + ranges[b] · (cos, sin)(theta + angles[b])``, with
``sensor_i`` the sensor's ``offset`` turned by ``theta``. The compiled loop makes no
``(N, B)`` temporaries; its arithmetic is numpy's, in the same order (the same bits).
"""

from __future__ import annotations

import math

import numpy as np

from backend.slam.kernels._jit import kernel

CELL_BIAS = 1 << 20  # cell indices within ±2**20 (10 km at 1 cm) pack into 21 bits each


def endpoints_numpy(
    poses: np.ndarray, offset_x: float, offset_y: float, ranges: np.ndarray, angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """End points ``(N, B)`` of beams ``ranges``, ``angles`` ``(B,)`` from ``poses`` ``(N, 3)``."""
    cos_t, sin_t = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    sx = poses[:, 0] + cos_t * offset_x - sin_t * offset_y
    sy = poses[:, 1] + sin_t * offset_x + cos_t * offset_y
    beam = poses[:, 2:3] + angles[None, :]
    return sx[:, None] + ranges * np.cos(beam), sy[:, None] + ranges * np.sin(beam)


@kernel
def endpoints(
    poses: np.ndarray, offset_x: float, offset_y: float, ranges: np.ndarray, angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`endpoints_numpy`, compiled."""
    n, beams = poses.shape[0], angles.size
    ex = np.empty((n, beams), dtype=np.float64)
    ey = np.empty((n, beams), dtype=np.float64)
    for i in range(n):
        theta = poses[i, 2]
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        sx = poses[i, 0] + cos_t * offset_x - sin_t * offset_y
        sy = poses[i, 1] + sin_t * offset_x + cos_t * offset_y
        for b in range(beams):
            beam = theta + angles[b]
            ex[i, b] = sx + ranges[b] * math.cos(beam)
            ey[i, b] = sy + ranges[b] * math.sin(beam)
    return ex, ey


def hit_cells_numpy(
    map_ids: np.ndarray,
    poses: np.ndarray,
    offset_x: float,
    offset_y: float,
    ranges: np.ndarray,
    angles: np.ndarray,
    resolution_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct ``(map, ix, iy)`` of the cells that the end points (:func:`endpoints_numpy`)
    from ``poses`` ``(N, 3)`` fall in, map ``map_ids[i]`` for pose ``i``; ascending by one
    packed int64 key (map, then ix, then iy)."""
    ex, ey = endpoints_numpy(poses, offset_x, offset_y, ranges, angles)
    ix = np.floor(ex / resolution_m).astype(np.int64)
    iy = np.floor(ey / resolution_m).astype(np.int64)
    ids = np.broadcast_to(np.asarray(map_ids, dtype=np.int64)[:, None], ix.shape)
    key = np.unique((ids << 42) | ((ix + CELL_BIAS) << 21) | (iy + CELL_BIAS))
    mask = (1 << 21) - 1
    return key >> 42, ((key >> 21) & mask) - CELL_BIAS, (key & mask) - CELL_BIAS


@kernel
def hit_cells(
    map_ids: np.ndarray,
    poses: np.ndarray,
    offset_x: float,
    offset_y: float,
    ranges: np.ndarray,
    angles: np.ndarray,
    resolution_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`hit_cells_numpy`, compiled (each end point as :func:`endpoints` works it out)."""
    n, beams = poses.shape[0], angles.size
    keys = np.empty(n * beams, dtype=np.int64)
    for i in range(n):
        theta = poses[i, 2]
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        sx = poses[i, 0] + cos_t * offset_x - sin_t * offset_y
        sy = poses[i, 1] + sin_t * offset_x + cos_t * offset_y
        high = np.int64(map_ids[i]) << 42
        for b in range(beams):
            beam = theta + angles[b]
            ix = np.int64(math.floor((sx + ranges[b] * math.cos(beam)) / resolution_m))
            iy = np.int64(math.floor((sy + ranges[b] * math.sin(beam)) / resolution_m))
            keys[i * beams + b] = high | ((ix + CELL_BIAS) << 21) | (iy + CELL_BIAS)
    ascending = True  # maps in ascending order (one per particle): each pose's keys sort alone
    for i in range(1, n):
        ascending = ascending and map_ids[i] > map_ids[i - 1]
    if ascending:
        for i in range(n):
            keys[i * beams : (i + 1) * beams].sort()
    else:
        keys.sort()
    count = 0
    for k in range(keys.size):
        if k == 0 or keys[k] != keys[k - 1]:
            keys[count] = keys[k]
            count += 1
    mask = (1 << 21) - 1
    m = np.empty(count, dtype=np.int64)
    cx = np.empty(count, dtype=np.int64)
    cy = np.empty(count, dtype=np.int64)
    for k in range(count):
        m[k] = keys[k] >> 42
        cx[k] = ((keys[k] >> 21) & mask) - CELL_BIAS
        cy[k] = (keys[k] & mask) - CELL_BIAS
    return m, cx, cy


@kernel
def free_rays(
    pose: np.ndarray,
    ranges: np.ndarray,
    angles: np.ndarray,
    offset_x: float,
    offset_y: float,
    min_range_m: float,
    max_range_m: float,
    reach_m: float,
    stride: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``occupancy_mapping.free_rays_numpy``, compiled: ``(beams, x0, y0, x1, y1)`` of the
    rays of one scan from ``pose`` (3,) that clear space; a returned beam up to its end, one
    without a return up to ``max_range_m``; none beyond ``reach_m``; every ``stride``-th."""
    n = ranges.size
    length = np.zeros(n)
    count = 0
    for b in range(n):
        r = ranges[b]
        if math.isfinite(r) and r >= min_range_m and r < max_range_m:
            length[b] = r  # a return
        elif math.isnan(r) or r >= max_range_m:
            length[b] = max_range_m  # nothing within range
        length[b] = min(length[b], reach_m)
        if length[b] > 0.0 and b % stride == 0:
            count += 1
    beams = np.empty(count, dtype=np.int64)
    x0, y0 = np.empty(count), np.empty(count)
    x1, y1 = np.empty(count), np.empty(count)
    theta = pose[2]
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    sx = pose[0] + cos_t * offset_x - sin_t * offset_y
    sy = pose[1] + sin_t * offset_x + cos_t * offset_y
    k = 0
    for b in range(n):
        if length[b] > 0.0 and b % stride == 0:
            beam = theta + angles[b]
            beams[k], x0[k], y0[k] = b, sx, sy
            x1[k] = sx + length[b] * math.cos(beam)
            y1[k] = sy + length[b] * math.sin(beam)
            k += 1
    return beams, x0, y0, x1, y1


def warm_up() -> None:
    poses = np.zeros((1, 3))
    ranges = np.ones(2)
    endpoints(poses, 0.0, 0.0, ranges, ranges)
    hit_cells(np.zeros(1, dtype=np.int64), poses, 0.0, 0.0, ranges, ranges, 0.01)
    free_rays(poses[0], ranges, ranges, 0.0, 0.0, 0.0, 2.0, math.inf, 1)
