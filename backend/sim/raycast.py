"""Exact ray casting through a world's wall cells: the true distances every range sensor starts from.

A ray from (x, y) enters a new cell each time it crosses a vertical grid line
(an "x event") or a horizontal one (a "y event"). Instead of stepping cell by
cell in Python (a DDA), all crossings of all rays in a stretch of distance are
computed at once with numpy, the cell each crossing enters is looked up, and
the smallest crossing distance that enters a wall cell is the range. The result
is exact to the wall cell's boundary, up to floating-point rounding.

Conventions:

- A wall cell is a closed square: a ray that touches a wall corner or runs
  along a wall's edge hits it (rays never slip between two diagonal wall
  pixels). The outside of the image is solid wall.
- A ray that starts inside a wall cell (or outside the image) has range 0.
- Nothing within ``max_range_m`` gives ``inf`` (never NaN: NaN is reserved for
  a sensor's "no return", which the sensor models decide on).
"""

from __future__ import annotations

import math

import numpy as np

from backend.sim.world import World

SINGLE_PASS_CELLS = 128
"""Rays up to this long (in cells) are cast in one numpy pass over all their grid crossings."""
FIRST_CHUNK_CELLS = 32
CHUNK_GROWTH = 2.0
"""Longer rays march in chunks of growing length (32, 64, 128, ... cells), so an 8 m lidar does
not allocate all its crossings at once and beams that hit early drop out after a short pass."""

_CORNER_EPS_CELLS = 1e-9
"""A crossing this close to a grid corner checks the cells on both sides (closed-square walls)."""


class RayCaster:
    """Casts rays in one world; holds the padded occupancy grid it needs, built once."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._resolution_m = float(world.resolution_m)
        self._origin_x_m = float(world.origin[0])
        self._origin_y_m = float(world.origin[1])
        # Rows counted upwards (index = floor(v)), with a one-cell ring of wall around the
        # image: clipping an index into the padded grid then always lands on wall outside.
        occupied_up = np.asarray(world.occupied, dtype=bool)[::-1]
        padded = np.pad(occupied_up, 1, constant_values=True)
        self._rows_padded, self._cols_padded = padded.shape
        self._occupied_flat = np.ascontiguousarray(padded).ravel()

    def _is_wall_cell(self, row_up: np.ndarray, col: np.ndarray) -> np.ndarray:
        """Occupancy of cells by (row counted upwards, column); anything outside is wall."""
        r = np.clip(row_up + 1, 0, self._rows_padded - 1)
        c = np.clip(col + 1, 0, self._cols_padded - 1)
        return self._occupied_flat[r * self._cols_padded + c]

    def cast_rays(
        self, x_m: float, y_m: float, angles_rad: np.ndarray, max_range_m: float
    ) -> np.ndarray:
        """Return the distance (m) from (x, y) along each world-frame angle to the first wall.

        ``inf`` where no wall lies within ``max_range_m``; 0 if (x, y) is inside a wall.
        """
        angles = np.asarray(angles_rad, dtype=np.float64).ravel()
        ranges = np.full(angles.shape, np.inf)
        res = self._resolution_m
        u0 = (float(x_m) - self._origin_x_m) / res  # position in cell units, x
        v0 = (float(y_m) - self._origin_y_m) / res  # position in cell units, y up
        start_wall = self._is_wall_cell(
            np.array([math.floor(v0)], dtype=np.int64), np.array([math.floor(u0)], dtype=np.int64)
        )
        if bool(start_wall[0]):
            ranges[:] = 0.0
            return ranges
        max_t = float(max_range_m) / res
        if angles.size == 0 or not max_t > 0:
            return ranges

        cos_a, sin_a = np.cos(angles), np.sin(angles)
        active = np.arange(angles.size)
        t_start = 0.0
        chunk_cells = max_t if max_t <= SINGLE_PASS_CELLS else float(FIRST_CHUNK_CELLS)
        while active.size:
            t_end = min(t_start + chunk_cells, max_t)
            cos_active, sin_active = cos_a[active], sin_a[active]
            t_hit = np.minimum(
                self._first_wall_crossing(u0, v0, cos_active, sin_active, t_start, t_end, True),
                self._first_wall_crossing(v0, u0, sin_active, cos_active, t_start, t_end, False),
            )
            hit = t_hit <= t_end
            ranges[active[hit]] = t_hit[hit] * res
            active = active[~hit]
            if t_end >= max_t:
                break
            t_start, chunk_cells = t_end, chunk_cells * CHUNK_GROWTH
        return ranges

    def _first_wall_crossing(
        self,
        p0: float,
        q0: float,
        dp: np.ndarray,
        dq: np.ndarray,
        t_start: float,
        t_end: float,
        along_x: bool,
    ) -> np.ndarray:
        """Per ray, the smallest t (cells) in [t_start, t_end] at which it crosses a grid line of
        axis p into a wall cell; > t_end if none. ``p`` is x when ``along_x``, else y.

        Crossings before t_start were checked by the previous stretch (or lie behind the
        start), so t is clamped up to t_start: the cell looked up there is the one the ray is
        in, which is free. Crossings beyond t_end are clamped to t_end + 1 and so rejected.
        """
        n_events = math.ceil(t_end - t_start) + 3  # crossings in the stretch, plus margin
        going_up = dp >= 0.0
        p_at_start = p0 + t_start * dp
        # Begin one grid line at or before the stretch and step towards the ray's direction.
        first_line = np.where(going_up, np.floor(p_at_start), np.ceil(p_at_start))
        step = np.where(going_up, 1.0, -1.0)
        lines = first_line[:, None] + step[:, None] * _arange(n_events)
        inv_dp = 1.0 / np.where(dp == 0.0, 1e-300, dp)  # parallel rays: t far beyond the stretch
        t = np.clip((lines - p0) * inv_dp[:, None], t_start, t_end + 1.0)
        # The cell entered across line k is k going up and k - 1 going down; +1 for the padding.
        entered_p = (lines + going_up[:, None]).astype(np.int64)
        q = q0 + t * dq[:, None]
        cols = self._cols_padded
        if along_x:
            p_offset = np.clip(entered_p, 0, cols - 1)
            q_limit, q_stride = self._rows_padded - 1, cols
        else:
            p_offset = np.clip(entered_p, 0, self._rows_padded - 1) * cols
            q_limit, q_stride = cols - 1, 1
        occupied = self._occupied_flat
        q_low = np.floor(q - _CORNER_EPS_CELLS)
        wall = occupied[p_offset + np.clip(q_low.astype(np.int64) + 1, 0, q_limit) * q_stride]
        # Within eps of a grid corner, also look at the cell on the other side: walls are
        # closed squares, so a ray cannot slip between two diagonal wall cells.
        near_corner = np.flatnonzero(q - q_low >= 1.0 - 2.0 * _CORNER_EPS_CELLS)
        if near_corner.size:
            q_high = np.clip(q_low.ravel()[near_corner].astype(np.int64) + 2, 0, q_limit)
            wall.ravel()[near_corner] |= occupied[p_offset.ravel()[near_corner] + q_high * q_stride]
        return np.where(wall, t, np.inf).min(axis=1)


def _arange(n: int) -> np.ndarray:
    """0, 1, ..., n - 1 as floats, cached: the ray caster asks for the same few lengths."""
    cached = _ARANGE_CACHE.get(n)
    if cached is None:
        cached = _ARANGE_CACHE[n] = np.arange(n, dtype=np.float64)
    return cached


_ARANGE_CACHE: dict[int, np.ndarray] = {}


def cast_rays(
    world: World, x_m: float, y_m: float, angles_rad: np.ndarray, max_range_m: float
) -> np.ndarray:
    """One-off ray cast; build a :class:`RayCaster` once when casting many scans in one world."""
    return RayCaster(world).cast_rays(x_m, y_m, angles_rad, max_range_m)
