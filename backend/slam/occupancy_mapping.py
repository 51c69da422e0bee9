"""Occupancy grid mapping with known poses (Probabilistic Robotics, ch. 9): the inverse sensor model.

A beam that returns at range r says "the cells along the beam are free, the
cell at its end is occupied"; a beam with no return (NaN) says "free up to the
sensor's range" and nothing about occupancy. Evidence is added in log-odds,
``l = log(p / (1 - p))``, so that independent observations simply add.

Two robustness rules, found in the feasibility prototype (docs/slam_tuning.md), keep wrong IR
readings out of the map:

* a cell needs two hits before it counts as occupied: ``log_odds_hit`` is
  chosen so that one hit stays below ``occupied_log_odds`` and two exceed it;
  and a cell is hit at most once per scan;
* a beam whose free path crosses a strongly occupied cell (well before its own
  end) went through a wall, so it is an outlier: it clears nothing.

Rays are traversed exactly (every cell the segment passes through, corners
touched in a single point excluded), in a compiled loop (``kernels.rays``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.slam.cone_model import free_space_ranges, free_space_sensor, hit_endpoints
from backend.slam.geometry import SensorGeometry, beam_endpoints, returned_beams, sensor_origins
from backend.slam.kernels import beams as beam_kernels
from backend.slam.kernels import rays as ray_kernels
from backend.slam.tile_map import TiledMaps, sorted_unique

UNKNOWN_BYTE = 255
"""Display encoding: 0 … 254 is the occupancy probability x 254; 255 marks a cell never observed."""


@dataclass(frozen=True)
class InverseSensorModel:
    """Log-odds increments and thresholds; defaults implement the two-hit rule."""

    log_odds_hit: float = 0.85  # p = 0.70 per hit: one hit < occupied_log_odds < two hits
    log_odds_miss: float = -0.4  # p = 0.40 per pass
    occupied_log_odds: float = 1.2  # at or above: occupied (p ≈ 0.77)
    free_log_odds: float = -0.35  # at or below: free (one clean pass is enough)
    blocking_log_odds: float = 2.5  # a free path through this (three hits) is an outlier beam
    guard_cells: int = 2  # cells before a beam's end not checked for blocking (range noise)
    free_range_m: float | None = None  # cap on how far a beam clears space (long lidar beams)


def log_odds(probability: np.ndarray | float) -> np.ndarray:
    p = np.asarray(probability, dtype=np.float64)
    return np.log(p / (1.0 - p))


def probability(log_odds_value: np.ndarray) -> np.ndarray:
    return 1.0 - 1.0 / (1.0 + np.exp(np.asarray(log_odds_value, dtype=np.float64)))


def display_bytes(log_odds_value: np.ndarray) -> np.ndarray:
    """uint8 cells for the live view: round(254 · p(occupied)), 255 where nothing was observed."""
    value = np.asarray(log_odds_value, dtype=np.float32)  # float32: the live view, every step
    out = np.rint(np.float32(254.0) / (np.float32(1.0) + np.exp(-value))).astype(np.uint8)
    out[value == 0.0] = UNKNOWN_BYTE
    return out


# ------------------------------------------------------------- ray traversal


def traverse_cells(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, resolution_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every cell each segment passes through, in order from its start.

    Returns ``(segment, ix, iy)`` flat arrays. The segment enters a new cell at
    each grid line it crosses; the crossings of each segment are taken in the order of
    the parameter ``t`` in [0, 1], and the cell of each non-empty interval's midpoint is
    the cell crossed there (a compiled loop, ``kernels.rays``).
    """
    u0, v0 = np.asarray(x0) / resolution_m, np.asarray(y0) / resolution_m
    u1, v1 = np.asarray(x1) / resolution_m, np.asarray(y1) / resolution_m
    return ray_kernels.traverse_cells(*(np.ravel(a) for a in (u0, v0, u1, v1)))


# ------------------------------------------------------------- integration


def integrate_hits(
    maps: TiledMaps,
    map_ids: np.ndarray,
    poses: np.ndarray,
    ranges_m: np.ndarray,
    sensor: SensorGeometry,
    model: InverseSensorModel,
) -> None:
    """Add one hit, per scan, to the end cell of every returned beam, in map ``map_ids[i]``
    seen from ``poses[i]``. This is all a particle's own map holds."""
    beams = returned_beams(ranges_m, sensor)
    if not beams.any():
        return
    if sensor.is_cone:  # on the arc, where the reading is best explained (cone_model)
        ex, ey = hit_endpoints(maps, map_ids, poses, ranges_m, sensor, model.occupied_log_odds)
        ix, iy = maps.cell_of(ex, ey)
        ids = np.broadcast_to(np.asarray(map_ids, dtype=np.int64).reshape(-1, 1), ix.shape)
        m, cx, cy = unique_cells(ids.ravel(), ix.ravel(), iy.ravel())
        maps.add(m, cx, cy, model.log_odds_hit, cells_unique=True)
        return
    angles = np.asarray(sensor.beam_angles_rad, dtype=np.float64)[beams]
    ox, oy = sensor.offset_m
    # The end points' cells, one hit per cell and scan: many laser beams ending in one cell
    # are one observation (a compiled loop, ``kernels.beams``).
    m, cx, cy = beam_kernels.hit_cells(
        np.ascontiguousarray(map_ids, dtype=np.int64).reshape(-1),
        np.ascontiguousarray(poses, dtype=np.float64),
        float(ox),
        float(oy),
        np.ascontiguousarray(ranges_m, dtype=np.float64)[beams],
        angles,
        maps.resolution_m,
    )
    maps.add(m, cx, cy, model.log_odds_hit, cells_unique=True)


_CELL_BIAS = 1 << 20  # cell indices within ±2**20 (10 km at 1 cm) pack into 21 bits each


def unique_cells(
    ids: np.ndarray, ix: np.ndarray, iy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct (id, ix, iy) triples (id: a map, or a scan; below 2**21), via one packed int64
    key (much faster than unique rows)."""
    key = (ids << 42) | ((ix + _CELL_BIAS) << 21) | (iy + _CELL_BIAS)
    key = sorted_unique(key)
    mask = (1 << 21) - 1
    return key >> 42, ((key >> 21) & mask) - _CELL_BIAS, (key & mask) - _CELL_BIAS


def redundant_beam_stride(sensor: SensorGeometry, resolution_m: float, reach_m: float) -> int:
    """How many neighbouring beams one free-space ray can stand for.

    Neighbouring rays of a dense laser (682 over 240°) are closer together than a
    cell even at their full reach, so they clear the same cells; tracing every
    k-th of them clears nearly the same space at 1/k of the cost. Short or
    sparse scans (the EV3's 36 beams at 10°) keep every beam.
    """
    angles = np.sort(np.asarray(sensor.beam_angles_rad, dtype=np.float64))
    if angles.size < 2 or reach_m <= 0:
        return 1
    spacing = float(np.median(np.diff(angles)))
    if spacing <= 0:
        return 1
    return max(1, int(resolution_m / (reach_m * spacing)))


def free_rays(
    pose: np.ndarray,
    ranges_m: np.ndarray,
    sensor: SensorGeometry,
    model: InverseSensorModel,
    beam_stride: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The free-space rays of one scan from ``pose`` (3,): ``(beams, x0, y0, x1, y1)``, the
    index of each beam that clears space and its segment from the sensor to where it stops.

    Returned beams clear up to their end; beams without a return clear up to the sensor's
    range (capped by ``model.free_range_m``). ``beam_stride = k`` keeps every k-th beam.
    A compiled loop (``kernels.beams``); :func:`free_rays_numpy` is the same in numpy.
    """
    ox, oy = sensor.offset_m
    reach = math.inf if model.free_range_m is None else float(model.free_range_m)
    return beam_kernels.free_rays(
        np.ascontiguousarray(pose, dtype=np.float64).reshape(3),
        np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1),
        np.ascontiguousarray(sensor.beam_angles_rad, dtype=np.float64),
        float(ox), float(oy), float(sensor.min_range_m), float(sensor.max_range_m),
        reach, int(beam_stride),
    )  # fmt: skip


def free_rays_numpy(
    pose: np.ndarray,
    ranges_m: np.ndarray,
    sensor: SensorGeometry,
    model: InverseSensorModel,
    beam_stride: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`free_rays` in numpy (the reference the tests compare the kernel with)."""
    ranges = np.asarray(ranges_m, dtype=np.float64)
    hit = returned_beams(ranges, sensor)
    no_return = np.isnan(ranges) | (np.nan_to_num(ranges, nan=0.0) >= sensor.max_range_m)
    length = np.where(hit, ranges, np.where(no_return, sensor.max_range_m, 0.0))
    if model.free_range_m is not None:
        length = np.minimum(length, model.free_range_m)
    use = length > 0
    if beam_stride > 1:
        use[np.arange(use.size) % beam_stride != 0] = False
    beams = np.flatnonzero(use)
    if beams.size == 0:
        nothing = np.zeros(0, dtype=np.float64)
        return beams, nothing, nothing, nothing, nothing
    poses = np.asarray(pose, dtype=np.float64).reshape(1, 3)
    angles = np.asarray(sensor.beam_angles_rad)[use]
    ex, ey = beam_endpoints(poses, sensor, length[use], angles)
    sx, sy = sensor_origins(poses, sensor)
    n = beams.size
    return beams, np.repeat(sx, n), np.repeat(sy, n), ex[0], ey[0]


def ray_cells(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, resolution_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(ray, ix, iy, clears)``: every cell each ray passes through (:func:`traverse_cells`),
    and whether the ray clears it: not its end cell, which is the hit of a returned beam
    and only partly seen on a clipped one."""
    seg, ix, iy = traverse_cells(x0, y0, x1, y1, resolution_m)
    end_ix = np.floor(x1 / resolution_m).astype(np.int64)
    end_iy = np.floor(y1 / resolution_m).astype(np.int64)
    clears = ~((ix == end_ix[seg]) & (iy == end_iy[seg]))
    return seg, ix, iy, clears


def blocked_rays(
    seg: np.ndarray, level: np.ndarray, ray_count: int, model: InverseSensorModel
) -> np.ndarray:
    """Which of ``ray_count`` rays went through a wall: a cell at or above
    ``blocking_log_odds`` (``level``, per cell of :func:`ray_cells`) before the last
    ``guard_cells`` of the ray. ``seg`` must be ascending, as :func:`ray_cells` gives it."""
    cells_per_ray = np.bincount(seg, minlength=ray_count)
    first_cell = np.cumsum(cells_per_ray) - cells_per_ray  # where each ray's cells begin
    position = np.arange(seg.size) - first_cell[seg]  # index of the cell along its ray
    from_end = cells_per_ray[seg] - 1 - position
    blocking = (level >= model.blocking_log_odds) & (from_end > model.guard_cells)
    blocked = np.zeros(ray_count, dtype=bool)
    blocked[seg[blocking]] = True
    return blocked


def free_cells(
    pose: np.ndarray,
    ranges_m: np.ndarray,
    sensor: SensorGeometry,
    resolution_m: float,
    model: InverseSensorModel,
    evidence: tuple[TiledMaps, int] | None = None,
    evidence_offset: TiledMaps | None = None,
    beam_stride: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells that one scan from ``pose`` (3,) observes as free, each once.

    Returned beams clear the cells before their end cell; beams without a return clear up
    to the sensor's range (see :func:`free_rays`). With ``evidence = (maps, map_id)``
    (plus, optionally, a free layer ``evidence_offset`` whose map 0 is added), beams whose
    path crosses a cell at or above ``blocking_log_odds`` before the last ``guard_cells``
    clear nothing. ``beam_stride = k`` traces only every k-th beam
    (see :func:`redundant_beam_stride`).
    """
    if sensor.is_cone:  # the cone's whole width up to the echo (cone_model)
        rays = free_space_sensor(sensor, resolution_m)
        sensor, ranges_m, beam_stride = rays, free_space_ranges(sensor, rays, ranges_m), 1
    beams, sx, sy, ex, ey = free_rays(pose, ranges_m, sensor, model, beam_stride)
    if beams.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if evidence_offset is None:
        # Traversal, blocking against one map and the distinct cells: one compiled loop.
        maps, map_id = evidence if evidence is not None else (_NO_EVIDENCE, 0)
        return ray_kernels.cleared_cells(
            sx / resolution_m, sy / resolution_m, ex / resolution_m, ey / resolution_m,
            *maps.tables(), map_id, evidence is not None,
            model.blocking_log_odds, model.guard_cells,
        )  # fmt: skip
    seg, ix, iy, clears = ray_cells(sx, sy, ex, ey, resolution_m)
    level = np.zeros(0, dtype=np.float32)  # the evidence along the rays, if checked
    if evidence is not None:
        maps, map_id = evidence
        level = maps.lookup(np.array(map_id), ix, iy)
        if evidence_offset is not None:
            level = level + evidence_offset.lookup(np.array(0), ix, iy)
    # The cells cleared by rays not blocked (:func:`blocked_rays`), each once (a compiled
    # loop, ``kernels.rays``).
    return ray_kernels.free_of_rays(
        seg, ix, iy, clears, level, beams.size, model.blocking_log_odds, model.guard_cells
    )


_NO_EVIDENCE = TiledMaps(1, 1.0)  # stands in for the evidence maps when none is checked


def integrate_scan(
    maps: TiledMaps,
    map_id: int,
    pose: np.ndarray,
    ranges_m: np.ndarray,
    sensor: SensorGeometry,
    model: InverseSensorModel,
    free_layer: TiledMaps | None = None,
) -> None:
    """Full inverse sensor model for one pose: hits into ``maps[map_id]``, free space into
    ``free_layer`` (map 0) if given, else into the same map. Blocking is checked first,
    against the map as it was before this scan."""
    pose = np.asarray(pose, dtype=np.float64)
    fx, fy = free_cells(
        pose,
        ranges_m,
        sensor,
        maps.resolution_m,
        model,
        evidence=(maps, map_id),
        evidence_offset=free_layer,
    )
    integrate_hits(maps, np.array([map_id]), pose.reshape(1, 3), ranges_m, sensor, model)
    target, target_id = (free_layer, 0) if free_layer is not None else (maps, map_id)
    target.add(np.array(target_id), fx, fy, model.log_odds_miss, cells_unique=True)
