"""The map for the exports: every processed scan integrated again along one path.

While the filter runs, a particle's map holds only hits, and free space is drawn
once per step from whichever particle was best then. Which path was right is
known only at the end, so the exports (and the live map when a run pauses) are
rebuilt along the best particle's final path: first all hits, then free space
with the blocking rule checked against those hits.
"""

from __future__ import annotations

import numpy as np

from backend.slam.geometry import SensorGeometry
from backend.slam.grid_map import OccupancyGrid
from backend.slam.occupancy_mapping import integrate_hits
from backend.slam.settings import SlamSettings
from backend.slam.settled_free_space import SettledFreeSpace
from backend.slam.tile_map import TiledMaps


def hits_along(
    path: np.ndarray, scans: list[np.ndarray], sensor: SensorGeometry, settings: SlamSettings
) -> TiledMaps:
    """One hit map of every scan seen from its pose of ``path`` (one pose per scan)."""
    mapper = settings.inverse_sensor_model()
    hits = settings.hit_maps(1)
    for pose, ranges in zip(path, scans, strict=True):
        integrate_hits(hits, np.array([0]), pose[None, :], ranges, sensor, mapper)
    return hits


def free_layer_along(
    path: np.ndarray,
    scans: list[np.ndarray],
    sensor: SensorGeometry,
    settings: SlamSettings,
    evidence: tuple[TiledMaps, int],
) -> TiledMaps:
    """Free space of every scan from its pose of ``path``, each beam checked for blocking
    against the hits of ``evidence`` (maps, map id): what drawing each scan's
    ``free_cells`` into an empty layer in path order gives, with the rays of many scans
    traced at once (``settled_free_space``)."""
    if len(path) != len(scans):
        raise ValueError(f"{len(path)} poses for {len(scans)} scans")
    return SettledFreeSpace(sensor, settings).update(path, scans, evidence)


def dense_grid(
    hits: TiledMaps,
    hit_id: int,
    free: TiledMaps,
    settings: SlamSettings,
    trajectory: np.ndarray,
) -> OccupancyGrid:
    """Hits plus free layer as one dense grid (rows-down) over the cells either has seen."""
    bounds = [b for b in (hits.cell_bounds(hit_id), free.cell_bounds(0)) if b is not None]
    if not bounds:
        bounds = [(0, 0, 1, 1)]
    box = (
        min(b[0] for b in bounds),
        min(b[1] for b in bounds),
        max(b[2] for b in bounds),
        max(b[3] for b in bounds),
    )
    level = hits.dense(hit_id, box) + free.dense(0, box)
    resolution_m = settings.resolution_m
    return OccupancyGrid(
        log_odds=np.ascontiguousarray(level[::-1], dtype=np.float32),
        origin_xy_m=(box[0] * resolution_m, box[1] * resolution_m),
        resolution_m=resolution_m,
        occupied_log_odds=settings.occupied_log_odds,
        free_log_odds=settings.free_log_odds,
        trajectory=trajectory,
    )
