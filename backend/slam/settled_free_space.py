"""The free layer along one path, redrawn only where it changed since the last time.

Settling the free space (``engine.settle_free_space``, and the map rebuilt for the
exports) draws the free cells of every processed scan from its pose on the best
path, each ray checked for blocking against the best map's hits (the rule of
``occupancy_mapping.free_cells``). Drawing them all again at every pause costs
O(scans); late in a long run that is seconds.

A cell's value depends only on how many scans clear it: every scan adds the same
miss once per cell, clamped at the layer's floor. So the layer is kept as *counts*,
and the values are a table lookup of them. Between two settles a scan's cells
change only if its pose on the path changed, or if a cell its rays pass through
started or stopped blocking (the hits there crossed ``blocking_log_odds``). Tiles
whose content did not change are known by their slot and version (``tile_map``);
in the others the blocking cells are compared with those of the last settle, and
only the scans whose rays pass through a tile where they differ are traced again.
The result is exactly what drawing every scan again gives, including the layer's
root, which grows as the scans' writes in path order would grow it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.slam.cone_model import free_space_ranges, free_space_sensor
from backend.slam.geometry import SensorGeometry
from backend.slam.occupancy_mapping import (
    InverseSensorModel,
    blocked_rays,
    free_rays,
    ray_cells,
    unique_cells,
)
from backend.slam.settings import SlamSettings
from backend.slam.tile_map import TiledMaps, pack_tile_keys, unpack_tile_keys

CHUNK_CELLS = 250_000  # traversal scratch per pass: rays x the longest ray's crossings
TRACE_GROUPS = 4  # rays of a pass are traced in this many groups of about the same length
_COUNT_LIMIT = float(2**24)  # counts are whole float32 values, exact below this
_NO_BOX = np.array([2**62, 2**62, -(2**62), -(2**62)], dtype=np.int64)  # a scan that clears nothing
_NONE = np.zeros(0, dtype=np.int64)


def miss_values(settings: SlamSettings) -> np.ndarray:
    """float32 value of a free-layer cell cleared ``m`` times, for ``m = 0, 1, …`` until it
    stops changing (the floor): exactly what ``m`` writes of the miss into the layer give."""
    layer = settings.free_layer()
    miss = settings.inverse_sensor_model().log_odds_miss
    values = [np.float32(0.0)]
    origin = np.zeros(1, dtype=np.int64)
    while True:
        layer.add(np.array(0), origin, origin, miss, cells_unique=True)
        value = np.float32(layer.tile(0, 0, 0)[0, 0])
        if value == values[-1]:
            return np.array(values, dtype=np.float32)
        values.append(value)


@dataclass
class _Drawn:
    """What drawing scans against the hits found: their blocked beams, the tiles their rays
    pass through and the tile box of the cells they clear (their counts are already in)."""

    blocked: np.ndarray  # (scans, beams)
    tile_scan: np.ndarray  # (scan, tile key) for every tile the scans' rays pass through
    tile_key: np.ndarray
    boxes: np.ndarray  # (scans, 4) tile box of each scan's cleared cells; _NO_BOX: none


class SettledFreeSpace:
    """Free-space counts along the path of the last :meth:`update`; see the module docstring."""

    def __init__(self, sensor: SensorGeometry, settings: SlamSettings) -> None:
        # A cone sensor's scans are drawn as the rays that cover its cones (cone_model).
        self._cone = sensor if sensor.is_cone else None
        self._sensor = (
            free_space_sensor(sensor, settings.resolution_m) if sensor.is_cone else sensor
        )
        self._settings = settings
        self._model: InverseSensorModel = settings.inverse_sensor_model()
        self._values = miss_values(settings)
        self._shift = settings.tile_size_cells.bit_length() - 1
        self._reset(None)

    def _reset(self, evidence_maps: TiledMaps | None) -> None:
        s = self._settings
        self._evidence_maps = evidence_maps  # slots and versions mean something in one pool only
        self._counts = TiledMaps(1, s.resolution_m, s.tile_size_cells, -_COUNT_LIMIT, _COUNT_LIMIT)
        self._done = 0  # scans drawn; the first ``_done`` rows below are theirs
        self._poses = np.zeros((0, 3), dtype=np.float64)
        self._blocked = np.zeros((0, self._sensor.beam_count), dtype=bool)
        self._boxes = np.zeros((0, 4), dtype=np.int64)
        self._pair_scan = _NONE  # (scan, tile): the tiles each scan's rays pass through
        self._pair_tile = _NONE
        # The evidence's tiles at the last update: sorted keys, signatures, blocking cells.
        self._tile_keys = _NONE
        self._tile_signatures = _NONE
        self._tile_blocking = np.zeros((0, s.tile_size_cells**2 // 8), dtype=np.uint8)

    def update(
        self, path: np.ndarray, scans: list[np.ndarray], evidence: tuple[TiledMaps, int]
    ) -> TiledMaps:
        """The free layer of ``scans`` seen from ``path`` (one pose per scan), each ray checked
        for blocking against ``evidence = (maps, map id)``: a new layer, equal to drawing
        every scan's ``free_cells`` into an empty one in path order."""
        maps, map_id = evidence
        path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
        if self._cone is not None:
            scans = [free_space_ranges(self._cone, self._sensor, scan) for scan in scans]
        if len(scans) != path.shape[0]:
            raise ValueError(f"{path.shape[0]} poses for {len(scans)} scans")
        if maps is not self._evidence_maps or path.shape[0] < self._done:
            self._reset(maps)
        keys, signatures = maps.tile_signatures(map_id)
        moved, recheck, blocking = self._changed_scans(path, maps, map_id, keys, signatures)
        if moved.size:  # count out what they cleared from where they were
            self._draw(moved, self._poses[moved], scans, previous=self._blocked[moved])
        # The scans checked again first: the beams they had blocked come with them.
        todo = np.concatenate([recheck, moved, np.arange(self._done, path.shape[0])])
        drawn = self._draw(
            todo, path[todo], scans, evidence=evidence, previous=self._blocked[recheck]
        )
        self._remember(todo, path, drawn)
        self._tile_keys, self._tile_signatures, self._tile_blocking = keys, signatures, blocking
        return self._layer()

    def _changed_scans(
        self,
        path: np.ndarray,
        maps: TiledMaps,
        map_id: int,
        keys: np.ndarray,
        signatures: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(scans drawn before whose pose moved, the others whose rays pass through a tile
        whose blocking cells changed, the blocking cells of every tile of the evidence)."""
        every = np.union1d(keys, self._tile_keys)
        now = np.full(every.size, -1, dtype=np.int64)
        now[np.searchsorted(every, keys)] = signatures
        before = np.full(every.size, -1, dtype=np.int64)
        before[np.searchsorted(every, self._tile_keys)] = self._tile_signatures
        changed = every[now != before]
        blocking = self._blocking_cells(maps, map_id, keys, changed)
        done = self._done
        if done == 0:
            return _NONE, _NONE, blocking
        moved = np.any(path[:done] != self._poses[:done], axis=1)
        # The changed tiles whose blocking cells differ (a tile absent on one side has none).
        now_bits = _rows_for(changed, keys, blocking)
        before_bits = _rows_for(changed, self._tile_keys, self._tile_blocking)
        differ = changed[np.any(now_bits != before_bits, axis=1)]
        touched = np.zeros(done, dtype=bool)
        touched[self._pair_scan[np.isin(self._pair_tile, differ)]] = True
        return (
            np.flatnonzero(moved).astype(np.int64),
            np.flatnonzero(touched & ~moved).astype(np.int64),
            blocking,
        )

    def _blocking_cells(
        self, maps: TiledMaps, map_id: int, keys: np.ndarray, changed: np.ndarray
    ) -> np.ndarray:
        """Packed bits of the blocking cells of every tile ``keys``: those of the last update
        where the tile did not change, measured where it did."""
        size = self._settings.tile_size_cells
        bits = np.zeros((keys.size, size * size // 8), dtype=np.uint8)
        old = self._tile_keys
        if old.size and keys.size:
            at = np.minimum(np.searchsorted(old, keys), old.size - 1)
            kept = (old[at] == keys) & ~np.isin(keys, changed)
            bits[kept] = self._tile_blocking[at[kept]]
        else:
            kept = np.zeros(keys.size, dtype=bool)
        measure = np.flatnonzero(~kept)
        if measure.size:
            tx, ty = unpack_tile_keys(keys[measure])
            level = maps.tiles_at(map_id, tx, ty)
            blocking = (level >= self._model.blocking_log_odds).reshape(measure.size, -1)
            bits[measure] = np.packbits(blocking, axis=1)
        return bits

    def _remember(self, todo: np.ndarray, path: np.ndarray, drawn: _Drawn) -> None:
        """Keep what the scans in ``todo`` were drawn with (pose, blocked beams, tiles, box)."""
        total = path.shape[0]
        if total > self._poses.shape[0]:
            grow = max(total, 2 * self._poses.shape[0], 256) - self._poses.shape[0]
            self._poses = np.concatenate([self._poses, np.zeros((grow, 3))])
            self._blocked = np.concatenate(
                [self._blocked, np.zeros((grow, self._blocked.shape[1]), dtype=bool)]
            )
            self._boxes = np.concatenate([self._boxes, np.tile(_NO_BOX, (grow, 1))])
        self._poses[todo] = path[todo]
        self._blocked[todo] = drawn.blocked
        self._boxes[todo] = drawn.boxes
        redrawn = todo[todo < self._done]
        if redrawn.size:
            keep = ~np.isin(self._pair_scan, redrawn)
            self._pair_scan, self._pair_tile = self._pair_scan[keep], self._pair_tile[keep]
        self._pair_scan = np.concatenate([self._pair_scan, todo[drawn.tile_scan]])
        self._pair_tile = np.concatenate([self._pair_tile, drawn.tile_key])
        self._done = total

    def _draw(
        self,
        which: np.ndarray,
        poses: np.ndarray,
        scans: list[np.ndarray],
        *,
        evidence: tuple[TiledMaps, int] | None = None,
        previous: np.ndarray | None = None,
    ) -> _Drawn:
        """Trace the free rays of scans ``which`` from ``poses`` and change the counts.

        ``previous`` are the beams blocked (per scan and beam) when the first
        ``len(previous)`` scans were drawn before. Without ``evidence``, the cells those
        cleared are counted out. With it, rays are blocked as its hits say now: a scan's
        cells are counted in and those it cleared before out, unless it has the same
        beams blocked as before (then it clears the same cells). Scans are traced a chunk
        at a time, so each scan's blocked beams are known by the end of its chunk."""
        beams = self._sensor.beam_count
        blocked = np.zeros((which.size, beams), dtype=bool)
        boxes = np.tile(_NO_BOX, (which.size, 1))
        prior = np.zeros((which.size, beams), dtype=bool)
        had_prior = np.zeros(which.size, dtype=bool)
        if previous is not None:
            prior[: previous.shape[0]] = previous
            had_prior[: previous.shape[0]] = True
        tile_scan: list[np.ndarray] = [_NONE]
        tile_key: list[np.ndarray] = [_NONE]
        res = self._settings.resolution_m
        differs = np.zeros(which.size, dtype=bool)  # per scan, set as its chunk is traced
        per_chunk = self._scans_per_chunk()
        for first in range(0, which.size, per_chunk):
            end = min(first + per_chunk, which.size)
            rays = [
                free_rays(poses[i], scans[int(which[i])], self._sensor, self._model)
                for i in range(first, end)
            ]
            ray_scan = np.repeat(
                np.arange(first, end, dtype=np.int64),
                np.array([r[0].size for r in rays], dtype=np.int64),
            )
            if ray_scan.size:
                ray_beam, x0, y0, x1, y1 = (np.concatenate([r[j] for r in rays]) for j in range(5))
                order, seg, ix, iy, clears = _traced(x0, y0, x1, y1, res)
                scan_of_ray, beam_of_ray = ray_scan[order], ray_beam[order]
                cell_scan = scan_of_ray[seg]
                cleared_then = clears & ~prior[scan_of_ray, beam_of_ray][seg]
                if evidence is None:
                    self._count(cell_scan, ix, iy, cleared_then, -1.0)
                    continue
                maps, map_id = evidence
                level = maps.lookup(np.array(map_id), ix, iy)
                now = blocked_rays(seg, level, ray_scan.size, self._model)
                blocked[scan_of_ray[now], beam_of_ray[now]] = True
                differs[first:end] = ~had_prior[first:end] | np.any(
                    blocked[first:end] != prior[first:end], axis=1
                )
                cleared_now = clears & ~now[seg]
                gone = differs & had_prior  # drawn before, and clearing other cells now
                found = self._count(cell_scan, ix, iy, cleared_now & differs[cell_scan], 1.0)
                self._count(cell_scan, ix, iy, cleared_then & gone[cell_scan], -1.0)
                # The boxes of the scans whose cells did not change are those of before.
                same = unique_cells(
                    *(v[cleared_now & ~differs[cell_scan]] for v in (cell_scan, ix, iy))
                )
                self._widen(boxes, found)
                self._widen(boxes, same)
                tiles = unique_cells(cell_scan, ix >> self._shift, iy >> self._shift)
                tile_scan.append(tiles[0])
                tile_key.append(pack_tile_keys(tiles[1], tiles[2]))
        return _Drawn(blocked, np.concatenate(tile_scan), np.concatenate(tile_key), boxes)

    def _scans_per_chunk(self) -> int:
        """Scans traced in one pass: about CHUNK_CELLS of traversal scratch, each ray counted
        at the most crossings it can have."""
        reach_m = self._sensor.max_range_m
        if self._model.free_range_m is not None:
            reach_m = min(reach_m, self._model.free_range_m)
        per_ray = int(np.ceil(2 * reach_m / self._settings.resolution_m)) + 4
        return max(1, CHUNK_CELLS // (per_ray * max(1, self._sensor.beam_count)))

    def _count(
        self, scan: np.ndarray, ix: np.ndarray, iy: np.ndarray, where: np.ndarray, delta: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Add ``delta`` to the count of the cells where ``where``, once per scan and cell
        (a scan clears a cell once); returns those (scan, ix, iy)."""
        cells = unique_cells(scan[where], ix[where], iy[where])
        self._counts.add(np.array(0), cells[1], cells[2], delta)
        return cells

    def _widen(self, boxes: np.ndarray, cells: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Widen each scan's tile box to hold the cells (scan, ix, iy) it clears."""
        scan, ix, iy = cells
        if scan.size:
            tx, ty = ix >> self._shift, iy >> self._shift
            np.minimum.at(boxes[:, 0], scan, tx)
            np.minimum.at(boxes[:, 1], scan, ty)
            np.maximum.at(boxes[:, 2], scan, tx)
            np.maximum.at(boxes[:, 3], scan, ty)

    def _layer(self) -> TiledMaps:
        """A new free layer holding the values of the counts, with the root that drawing the
        scans in path order grows (only scans that widen the box drawn so far can grow it)."""
        layer = self._settings.free_layer()
        boxes = self._boxes[: self._done]
        drew = boxes[:, 0] <= boxes[:, 2]
        if drew.any():
            low = np.minimum.accumulate(boxes[:, :2], axis=0)
            high = np.maximum.accumulate(boxes[:, 2:], axis=0)
            widened = np.ones(boxes.shape[0], dtype=bool)
            widened[1:] = np.any(low[1:] != low[:-1], axis=1) | np.any(
                high[1:] != high[:-1], axis=1
            )
            for k in np.flatnonzero(widened & drew).tolist():
                layer.cover(*(int(v) for v in boxes[k]))
        tx, ty, counts = self._counts.tile_cells(0)
        cleared = np.any(counts > 0, axis=(1, 2))
        index = np.minimum(counts[cleared], self._values.size - 1).astype(np.int64)
        layer.set_tiles(0, tx[cleared], ty[cleared], self._values[index])
        return layer


def _rows_for(wanted: np.ndarray, keys: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``rows`` (aligned with the sorted ``keys``) at ``wanted``; zeros where absent."""
    out = np.zeros((wanted.size, rows.shape[1]), dtype=np.uint8)
    if keys.size and wanted.size:
        at = np.minimum(np.searchsorted(keys, wanted), keys.size - 1)
        found = keys[at] == wanted
        out[found] = rows[at[found]]
    return out


def _traced(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, resolution_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ray_cells` of rays, traced in groups of about the same length (the traversal
    pads each call to its longest ray): ``(order, ray, ix, iy, clears)`` where ``ray``
    indexes the rays in ``order``, ascending. Each ray's cells are what tracing it alone
    gives."""
    crossings = np.abs(np.floor(x1 / resolution_m) - np.floor(x0 / resolution_m)) + np.abs(
        np.floor(y1 / resolution_m) - np.floor(y0 / resolution_m)
    )
    order = np.argsort(crossings, kind="stable")
    parts = []
    for group in np.array_split(np.arange(order.size), min(TRACE_GROUPS, order.size)):
        rays = order[group]
        seg, ix, iy, clears = ray_cells(x0[rays], y0[rays], x1[rays], y1[rays], resolution_m)
        parts.append((seg + group[0], ix, iy, clears))
    seg, ix, iy, clears = (np.concatenate([part[j] for part in parts]) for j in range(4))
    return order, seg, ix, iy, clears
