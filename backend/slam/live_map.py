"""What the live viewers are sent of the best particle's map and path: only what changed.

Every update call sends the rows of the best particle's path that differ from the
path sent last; the tiles of the best map that differ from what was sent last are
asked for apart (``SlamEngine.changed_tiles``), when a viewer's frame is due: they
cost more than the filter step, and any number of steps in between makes one delta.
When the best particle switches, both are a small delta: maps share their tiles
copy-on-write and lineages share their past, so the two best maps differ in a few
tiles and the two paths only in their recent steps.

The tiles are sent cleaned (``live_hygiene``): lone occupied dots and free rays beyond
the walls are sent as unknown, as the exports write them; a tile whose cleaning changed
because of a change near it is sent too. The map itself keeps every cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.slam.live_hygiene import LiveHygiene, clean_tiles
from backend.slam.map_hygiene import CONFIRMED_FACTOR
from backend.slam.occupancy_mapping import InverseSensorModel, display_bytes
from backend.slam.pose import Pose, compose_rows
from backend.slam.tile_map import TiledMaps
from backend.slam.trajectory import AncestryTrajectories

_ABSENT = -1  # the signature of a tile that is not there (TiledMaps.signature_grid)
_NEVER_SENT = -2  # a signature no tile has: the tile is sent again


@dataclass(frozen=True)
class ChangedTile:
    """One tile of the best particle's map, as the live view draws it.

    ``cells`` is uint8 ``(size, size)`` rows-down (row 0 is the tile's top edge):
    0 … 254 is round(254 · p(occupied)), 255 is unknown (never observed, or removed by
    the map hygiene: a lone dot or a free ray beyond a wall).
    The tile covers ``[x0, x0 + size·res) x [y0, y0 + size·res)`` with
    ``(x0, y0) = origin_xy_m = (tx, ty) · size · res`` in the map frame.
    """

    tx: int
    ty: int
    origin_xy_m: tuple[float, float]
    resolution_m: float
    cells: np.ndarray


class CallLog:
    """One row per update call: its time, the processed step it follows, and the odometry
    since that step; growing arrays, so that a path's rows are composed in one numpy call."""

    def __init__(self) -> None:
        self._t = np.empty(256, dtype=np.float64)
        self._steps = np.empty(256, dtype=np.int64)
        self._since = np.empty((256, 3), dtype=np.float64)
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, t: float, step: int, since: Pose) -> None:
        if self._count == self._t.size:
            capacity = 2 * self._t.size
            self._t = np.resize(self._t, capacity)
            self._steps = np.resize(self._steps, capacity)
            self._since = np.resize(self._since, (capacity, 3))
        self._t[self._count] = t
        self._steps[self._count] = step
        self._since[self._count] = since
        self._count += 1

    @property
    def t(self) -> np.ndarray:
        return self._t[: self._count]

    @property
    def steps(self) -> np.ndarray:
        """The processed step each call follows (ascending)."""
        return self._steps[: self._count]

    @property
    def since(self) -> np.ndarray:
        """``(calls, 3)``: the odometry since that step (x, y, theta)."""
        return self._since[: self._count]

    def rows(self, path: np.ndarray, first_call: int = 0) -> np.ndarray:
        """Rows ``t, x, y, theta`` from call ``first_call`` on: each call's step of ``path``
        (poses ``(steps, 3)`` from the step of ``first_call``) composed with the odometry
        since it."""
        steps = self.steps[first_call:]
        out = np.empty((steps.size, 4), dtype=np.float64)
        if steps.size:
            out[:, 0] = self.t[first_call:]
            out[:, 1:] = compose_rows(path[steps - steps[0]], self.since[first_call:])
        return out


class LiveMap:
    """What the viewers were last sent, and what has changed since.

    The live map is the best particle's hits plus the shared free layer; the
    engine passes both in on every call, with the best particle's hit map id.
    ``confirmed_log_odds``: from this level a lone dot stays (map hygiene's rule 1).
    """

    def __init__(
        self,
        resolution_m: float,
        tile_size_cells: int,
        confirmed_log_odds: float = CONFIRMED_FACTOR * InverseSensorModel.occupied_log_odds,
    ) -> None:
        self.resolution_m = resolution_m
        self.tile_size_cells = tile_size_cells
        self.confirmed_log_odds = confirmed_log_odds
        self.hygiene = LiveHygiene(resolution_m, tile_size_cells)  # the cells as last sent
        # The hits' and the free layer's signatures of the tiles last sent, as grids over tile
        # coordinates from _sent_origin (tx, ty); -1 where the tile was not there.
        self._sent_origin = (0, 0)
        self._sent_hits = np.zeros((0, 0), dtype=np.int64)
        self._sent_free = np.zeros((0, 0), dtype=np.int64)
        self._path: list[int] = []  # particle index per processed step of the path last sent
        self._rows = np.zeros((0, 4), dtype=np.float64)  # the path's rows as last sent (capacity)
        self._row_count = 0

    # ------------------------------------------------------------------- tiles

    def changed_tiles(self, hits: TiledMaps, hit_id: int, free: TiledMaps) -> list[ChangedTile]:
        """Tiles of the live map whose content differs from what the last call sent, in
        ascending (tx, ty).

        A tile's content is identified by (slot, version) in the hit tiles and in
        the free layer, so a switch of the best particle costs a comparison of
        integer grids and sends exactly the tiles in which the two maps differ; a tile
        sent before that neither holds any more is sent again, as unknown. The tiles whose
        cleaning changed with them (a hit near a tile's border, a ray's other end) are sent
        as well.
        """
        hits_at = hits.signature_grid(hit_id)
        free_at = free.signature_grid(0)
        sent_at = (*self._sent_origin, self._sent_hits)
        grids = [g for g in (hits_at, free_at, sent_at) if g[2].size]
        if not grids:
            return []
        tx0 = min(g[0] for g in grids)
        ty0 = min(g[1] for g in grids)
        width = max(g[0] + g[2].shape[1] for g in grids) - tx0
        height = max(g[1] + g[2].shape[0] for g in grids) - ty0
        now_hits = _placed(hits_at, tx0, ty0, height, width)
        now_free = _placed(free_at, tx0, ty0, height, width)
        sent_hits = _placed(sent_at, tx0, ty0, height, width)
        sent_free = _placed((*self._sent_origin, self._sent_free), tx0, ty0, height, width)
        self._sent_origin, self._sent_hits, self._sent_free = (tx0, ty0), now_hits, now_free
        rows, cols = np.nonzero((now_hits != sent_hits) | (now_free != sent_free))
        order = np.lexsort((rows, cols))  # ascending tx, then ty
        tx, ty = cols[order] + tx0, rows[order] + ty0
        keys = list(zip(tx.tolist(), ty.tolist(), strict=True))
        if not keys:
            return []
        cells, confirmed = self._display(hits, hit_id, free, keys)
        also = self.hygiene.update(keys, cells, confirmed).difference(keys)
        keys = sorted(also.union(keys))
        return self._tiles(keys, self.hygiene.cleaned(keys))

    def all_tiles(self, hits: TiledMaps, hit_id: int, free: TiledMaps) -> list[ChangedTile]:
        """Every tile of the live map (for a viewer that connects mid-run), cleaned from
        scratch: the same cells as the tiles sent so far, whatever the steps in between."""
        keys = sorted(hits.tiles_of(hit_id).keys() | free.tiles_of(0).keys())
        if not keys:
            return []
        cells, confirmed = self._display(hits, hit_id, free, keys)
        cleaned = clean_tiles(self.resolution_m, self.tile_size_cells, keys, cells, confirmed)
        return self._tiles(keys, cleaned)

    def resend_all_tiles(self) -> None:
        """Send every tile the viewers have again on the next call: the free layer was
        replaced, and a new layer numbers its tiles afresh, so signatures say nothing (a
        tile only the old free space knew becomes unknown)."""
        sent = (self._sent_hits != _ABSENT) | (self._sent_free != _ABSENT)
        self._sent_hits = np.where(sent, _NEVER_SENT, _ABSENT)
        self._sent_free = self._sent_hits.copy()

    def _display(
        self, hits: TiledMaps, hit_id: int, free: TiledMaps, keys: list[tuple[int, int]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Display cells ``(n, S, S)`` uint8 of tiles of the live map (hits + free layer), rows
        up as the tile maps hold them, and the confirmed cells (map hygiene's rule 1)."""
        level = np.stack([hits.tile(hit_id, tx, ty) for tx, ty in keys])
        level += np.stack([free.tile(0, tx, ty) for tx, ty in keys])
        return display_bytes(level), level >= self.confirmed_log_odds

    def _tiles(self, keys: list[tuple[int, int]], cells: np.ndarray) -> list[ChangedTile]:
        """The tiles ``keys`` with their cells ``(n, S, S)`` rows up, sent rows-down."""
        size_m = self.tile_size_cells * self.resolution_m
        down = cells[:, ::-1]
        return [
            ChangedTile(
                tx=tx,
                ty=ty,
                origin_xy_m=(tx * size_m, ty * size_m),
                resolution_m=self.resolution_m,
                cells=np.ascontiguousarray(down[i]),
            )
            for i, (tx, ty) in enumerate(keys)
        ]

    # -------------------------------------------------------------------- path

    def revised_path(
        self, history: AncestryTrajectories, best: int, calls: CallLog
    ) -> tuple[int, np.ndarray]:
        """(first call, rows t, x, y, theta) of the best particle's path, one row per update
        call from the first that differs from the path last sent."""
        first_step = history.revise(best, self._path)
        steps = calls.steps
        first_call = min(int(np.searchsorted(steps, first_step, side="left")), len(calls) - 1)
        revised = calls.rows(history.poses_at(self._path, int(steps[first_call])), first_call)
        self._keep_rows(first_call, revised)
        return first_call, revised

    def _keep_rows(self, first_call: int, revised: np.ndarray) -> None:
        """Remember the rows sent, so that the whole path is at hand without reading it again."""
        end = first_call + revised.shape[0]
        if end > self._rows.shape[0]:
            grown = np.empty((max(end, 2 * self._rows.shape[0], 256), 4), dtype=np.float64)
            grown[:first_call] = self._rows[:first_call]
            self._rows = grown
        self._rows[first_call:end] = revised
        self._row_count = end

    def path_rows(self) -> np.ndarray:
        """Rows t, x, y, theta of the best particle's path as last sent, one per update call:
        what ``compose(path[k], since)`` gives for every call, kept up to date as a tail."""
        return self._rows[: self._row_count].copy()


def _placed(
    at: tuple[int, int, np.ndarray], tx0: int, ty0: int, height: int, width: int
) -> np.ndarray:
    """The signature grid ``at = (tx, ty, grid)`` within the box from (tx0, ty0)."""
    tx, ty, grid = at
    out = np.full((height, width), _ABSENT, dtype=np.int64)
    r, c = ty - ty0, tx - tx0
    out[r : r + grid.shape[0], c : c + grid.shape[1]] = grid
    return out
