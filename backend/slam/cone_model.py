"""A cone sensor's reading: the nearest surface within the cone is at r.

The EV3's ultrasonic sensor hears the first echo from anywhere in a cone about 30 degrees
wide (Probabilistic Robotics, ch. 6.3; Moravec and Elfes 1985 for mapping with it). Read as
a laser's end point on the beam's axis, as the engine first did, such a reading puts walls
where the axis ends: down the middle of a corridor when the echo came from the wall at the
cone's edge, and it turns the particles until their axis end points land on walls (the
loops came out turned by 25 degrees). What the reading says instead:

* **nothing is nearer than r anywhere in the cone**: free space over the cone's whole width
  up to r (:func:`free_space_sensor`: the cone as rays a cell or so apart);
* **a surface is somewhere on the arc at r**: a beam is as likely as the best of its arc's
  points (:func:`arc_rays`, which the likelihood field maximises over), and the hit goes to
  the arc point that explains the reading: the one nearest a wall already in the particle's
  map, else where the scan itself says the echo came from (:func:`echo_offsets_rad`);
* **no echo means little**: a wall met at a glancing angle reflects the sound away
  (specular reflection), so a cone without an echo clears nothing and is not weighed.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from backend.slam.geometry import SensorGeometry, beam_endpoints, returned_beams
from backend.slam.kernels.likelihood import nearest_obstacle_d2
from backend.slam.tile_map import TiledMaps

ARC_POINTS = 7  # points across the cone to weigh and place the hit: 5 degrees apart at 30
FREE_RAY_SPACING_CELLS = 1.5  # free-space rays this far apart at FREE_RAY_SPACING_REACH_M
FREE_RAY_SPACING_REACH_M = 1.2  # beyond, the neighbouring cones (10 degrees apart) fill in


def arc_offsets_rad(sensor: SensorGeometry, count: int = ARC_POINTS) -> np.ndarray:
    """Bearings across the cone, relative to its axis: ``count`` from edge to edge."""
    half = sensor.cone_half_angle_rad
    return np.linspace(-half, half, count) if count > 1 else np.zeros(1)


def arc_rays(
    sensor: SensorGeometry, ranges_m: np.ndarray, beams: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(angles (B, K), ranges (B, K))``: the arc of each of ``beams`` at its range, as K
    rays from the sensor, the axis in the middle (K = ARC_POINTS)."""
    offsets = arc_offsets_rad(sensor)
    axes = np.asarray(sensor.beam_angles_rad)[beams]
    angles = axes[:, None] + offsets[None, :]
    return angles, np.repeat(np.asarray(ranges_m)[beams][:, None], offsets.size, axis=1)


def echo_offsets_rad(sensor: SensorGeometry, ranges_m: np.ndarray) -> np.ndarray:
    """Where in its cone each beam's echo most likely came from, by the scan alone: (B,).

    A wall square to the beam answers on the axis, and the neighbouring beams, whose cones
    also hold the square direction, read the same range. A wall seen at a slant answers
    from the cone's edge nearest to square, and the neighbour on that side reads shorter.
    So: the edge towards a neighbour that reads shorter by more than the range noise, else
    the axis (near square, where the two differ by less, the axis is within a cell or two).
    Neighbours are the next beams in bearing, if their cones overlap this one's."""
    ranges = np.asarray(ranges_m, dtype=np.float64)
    half = sensor.cone_half_angle_rad
    out = np.zeros(ranges.size)
    if ranges.size < 2 or half <= 0.0:
        return out
    angles = np.asarray(sensor.beam_angles_rad, dtype=np.float64)
    order = np.argsort(angles)
    bearing = angles[order]
    got = np.where(returned_beams(ranges, sensor), ranges, np.inf)[order]
    nearest = got - sensor.noise_sd_m  # a neighbour must read shorter than this
    side = np.zeros(ranges.size)
    for step in (-1, 1):  # the previous beam in bearing, then the next (wrapping round)
        neighbour = np.roll(got, -step)
        gap = np.abs(
            np.remainder(np.roll(bearing, -step) - bearing + math.pi, 2 * math.pi) - math.pi
        )
        shorter = (gap < 2.0 * half) & (neighbour < nearest)
        side[shorter] = step
        nearest = np.where(shorter, neighbour, nearest)
    out[order] = np.where(np.isfinite(got), side * half, 0.0)
    return out


@functools.lru_cache(maxsize=16)
def free_space_sensor(sensor: SensorGeometry, resolution_m: float) -> SensorGeometry:
    """The cone sensor's free space as a sensor of rays: each cone becomes rays across its
    width, at most FREE_RAY_SPACING_CELLS apart at FREE_RAY_SPACING_REACH_M (or the range, if
    shorter), cone after cone in beam order. Same origin and range, no cone; with
    :func:`free_space_ranges` the usual free-space rules (end cell kept, blocking) apply."""
    half = sensor.cone_half_angle_rad
    reach = min(sensor.max_range_m, FREE_RAY_SPACING_REACH_M)
    count = max(3, math.ceil(2.0 * half * reach / (FREE_RAY_SPACING_CELLS * resolution_m)) + 1)
    axes = np.asarray(sensor.beam_angles_rad, dtype=np.float64)
    angles = (axes[:, None] + np.linspace(-half, half, count)[None, :]).ravel()
    return replace(sensor, beam_angles_rad=tuple(float(a) for a in angles), cone_half_angle_rad=0.0)


def free_space_ranges(
    cone: SensorGeometry, ray: SensorGeometry, ranges_m: np.ndarray
) -> np.ndarray:
    """A cone scan's ranges for the rays of ``ray`` = ``free_space_sensor(cone, ...)``: every
    ray of a cone with an echo reaches its range; a cone without one clears nothing (0)."""
    ranges = np.asarray(ranges_m, dtype=np.float64)
    echo = np.where(returned_beams(ranges, cone), ranges, 0.0)
    return np.repeat(echo, ray.beam_count // cone.beam_count)


EXPLAIN_WINDOW_CELLS = 2  # an arc point within this many cells of a wall is explained by it


def hit_endpoints(
    maps: TiledMaps,
    map_ids: np.ndarray,
    poses: np.ndarray,
    ranges_m: np.ndarray,
    sensor: SensorGeometry,
    occupied_log_odds: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Where each particle puts each returned cone's hit: ``(x, y)``, each (N, B).

    On the arc point nearest a wall already in the particle's own map (within
    EXPLAIN_WINDOW_CELLS), which is how a wall seen before is seen again; where no arc point
    is near one, at the echo's bearing by the scan alone (:func:`echo_offsets_rad`)."""
    beams = np.flatnonzero(returned_beams(ranges_m, sensor))
    arc_angles, arc_ranges = arc_rays(sensor, ranges_m, beams)
    n, count = poses.shape[0], arc_angles.shape[1]
    ex, ey = beam_endpoints(poses, sensor, arc_ranges.ravel(), arc_angles.ravel())
    res = maps.resolution_m
    d2 = nearest_obstacle_d2(
        *maps.tables(),
        np.ascontiguousarray(map_ids, dtype=np.int64).reshape(-1),
        ex / res,
        ey / res,
        EXPLAIN_WINDOW_CELLS,
        float(occupied_log_odds),
    ).reshape(n, beams.size, count)
    by_scan = echo_offsets_rad(sensor, ranges_m)[beams]
    scan_choice = np.rint(
        (by_scan + sensor.cone_half_angle_rad) / (2.0 * sensor.cone_half_angle_rad) * (count - 1)
    ).astype(np.int64)
    choice = np.where(np.isfinite(d2).any(axis=-1), d2.argmin(axis=-1), scan_choice[None, :])
    flat = np.arange(beams.size)[None, :] * count + choice
    return np.take_along_axis(ex, flat, axis=1), np.take_along_axis(ey, flat, axis=1)
