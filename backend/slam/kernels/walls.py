"""Straight walls in a scan (``wall_directions.wall_segments``), in one compiled pass.

The end points, in beam order, are cut into runs of neighbours, each run is split where it
bends (split-and-merge's split, depth first, the left piece before the right one), and a
total least squares line is fitted to each piece: what ``wall_directions`` does in numpy
(``wall_directions.wall_segments_numpy``), here without a Python call per run and piece.
The sums run in plain order, so the angles can differ from numpy's (whose dot products
and means sum in blocks) in the last bits.
"""

from __future__ import annotations

import math

import numpy as np

from backend.slam.kernels._jit import kernel


@kernel
def wall_segments(
    ranges: np.ndarray,
    angles: np.ndarray,
    hit: np.ndarray,
    offset_x: float,
    offset_y: float,
    wraps: bool,
    max_gap_m: float,
    split_m: float,
    min_points: int,
    min_length_m: float,
    min_angle_sd_rad: float,
    noise_sd_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(angle, angle_sd)`` of every wall fitted to the beams ``ranges``, ``angles`` (in
    angle order; ``hit``: has a return), from a robot at the origin; see the module."""
    n = ranges.size
    px = np.empty(n)
    py = np.empty(n)
    for k in range(n):  # the end points, as kernels.beams.endpoints gives them from (0, 0, 0)
        px[k] = offset_x + ranges[k] * math.cos(0.0 + angles[k])
        py[k] = offset_y + ranges[k] * math.sin(0.0 + angles[k])
    linked = np.zeros(n, dtype=np.bool_)  # beam i and beam i + 1 are on one wall
    for k in range(n):
        j = (k + 1) % n
        gap = math.hypot(px[j] - px[k], py[j] - py[k])
        linked[k] = hit[k] and hit[j] and gap <= max_gap_m
    if not wraps and n > 0:
        linked[n - 1] = False
    found_angle = np.empty(n)
    found_sd = np.empty(n)
    found = 0
    run = np.empty(n, dtype=np.int64)  # the beams of the run being gathered
    fit = (split_m, min_points, min_length_m, min_angle_sd_rad, noise_sd_m)
    all_linked = n > 0
    for k in range(n):
        all_linked = all_linked and linked[k]
    if all_linked:
        for k in range(n):
            run[k] = k
        found = _fit_run(px, py, run, n, fit, found_angle, found_sd, 0)
        return found_angle[:found], found_sd[:found]
    start = 0
    for k in range(n):
        if not linked[k]:
            start = k + 1  # start at a break so that a run across the wrap stays whole
            break
    length = 0
    for step in range(n):
        i = (start + step) % n
        if not hit[i]:
            continue
        run[length] = i
        length += 1
        if not linked[i]:
            found = _fit_run(px, py, run, length, fit, found_angle, found_sd, found)
            length = 0
    if length > 0:
        found = _fit_run(px, py, run, length, fit, found_angle, found_sd, found)
    return found_angle[:found], found_sd[:found]


@kernel
def _fit_run(
    px: np.ndarray,
    py: np.ndarray,
    run: np.ndarray,
    length: int,
    fit: tuple[float, int, float, float, float],
    found_angle: np.ndarray,
    found_sd: np.ndarray,
    found: int,
) -> int:
    """Split the run ``run[:length]`` where it bends, depth first, and fit a line to each
    piece long enough to be a wall, into ``found_*[found:]``; returns the new count."""
    split_m, min_points, min_length_m, min_angle_sd_rad, noise_sd_m = fit
    stack = np.empty((length + 1, 2), dtype=np.int64)  # pieces to split: [first, last]
    stack[0, 0], stack[0, 1] = 0, length - 1
    top = 1
    while top > 0:
        top -= 1
        first, last = stack[top, 0], stack[top, 1]
        worst = _worst_point(px, py, run, first, last, split_m)
        if worst >= 0:
            stack[top, 0], stack[top, 1] = worst, last  # the right piece, after the left
            stack[top + 1, 0], stack[top + 1, 1] = first, worst
            top += 2
            continue
        count = last - first + 1
        if count < min_points:
            continue
        mx = 0.0
        my = 0.0
        for k in range(first, last + 1):
            mx += px[run[k]]
            my += py[run[k]]
        mx /= count
        my /= count
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for k in range(first, last + 1):
            cx, cy = px[run[k]] - mx, py[run[k]] - my
            sxx += cx * cx
            syy += cy * cy
            sxy += cx * cy
        angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
        ca, sa = math.cos(angle), math.sin(angle)
        lo, hi, along2 = math.inf, -math.inf, 0.0
        for k in range(first, last + 1):
            along = (px[run[k]] - mx) * ca + (py[run[k]] - my) * sa
            lo, hi = min(lo, along), max(hi, along)
            along2 += along * along
        if hi - lo < min_length_m:
            continue
        across = 0.5 * (sxx + syy) - math.hypot(0.5 * (sxx - syy), sxy)
        residual_sd = math.sqrt(max(across, 0.0) / max(count - 2, 1))
        sd_m = max(residual_sd, noise_sd_m)
        found_angle[found] = angle % math.pi
        found_sd[found] = max(sd_m / math.sqrt(along2), min_angle_sd_rad)
        found += 1
    return found


@kernel
def _worst_point(
    px: np.ndarray, py: np.ndarray, run: np.ndarray, first: int, last: int, split_m: float
) -> int:
    """Where the piece ``run[first … last]`` is cut: its point furthest from the chord, if
    further than ``split_m`` and not an end; else -1 (the piece stays whole)."""
    if last - first + 1 < 3:
        return -1
    x0, y0 = px[run[first]], py[run[first]]
    chord_x, chord_y = px[run[last]] - x0, py[run[last]] - y0
    length = math.hypot(chord_x, chord_y)
    if length == 0.0:
        return -1
    nx, ny = -chord_y / length, chord_x / length
    worst, worst_distance = first, -1.0
    for k in range(first, last + 1):
        distance = abs((px[run[k]] - x0) * nx + (py[run[k]] - y0) * ny)
        if distance > worst_distance:
            worst, worst_distance = k, distance
    if worst_distance <= split_m or worst in (first, last):
        return -1
    return worst


def warm_up() -> None:
    values = np.linspace(0.0, 1.0, 6)
    hit = np.ones(6, dtype=np.bool_)
    wall_segments(values, values, hit, 0.0, 0.0, True, 0.2, 0.025, 4, 0.15, 0.01, 0.01)
