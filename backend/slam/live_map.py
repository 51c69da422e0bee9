"""What the live viewers are sent of the best particle's map and path: only what changed.

Every update call sends the tiles of the best map that differ from what was sent
last, and the rows of the best particle's path that differ from the path sent
last. When the best particle switches, both are a small delta: maps share their
tiles copy-on-write and lineages share their past, so the two best maps differ
in a few tiles and the two paths only in their recent steps.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from backend.slam.occupancy_mapping import display_bytes
from backend.slam.pose import Pose, compose
from backend.slam.tile_map import TiledMaps, unpack_tile_keys
from backend.slam.trajectory import AncestryTrajectories

_NOTHING = np.zeros(0, dtype=np.int64)
_NEVER_SENT = -2  # a signature no tile has: the tile is sent again


@dataclass(frozen=True)
class ChangedTile:
    """One tile of the best particle's map, as the live view draws it.

    ``cells`` is uint8 ``(size, size)`` rows-down (row 0 is the tile's top edge):
    0 … 254 is round(254 · p(occupied)), 255 is unknown (never observed).
    The tile covers ``[x0, x0 + size·res) x [y0, y0 + size·res)`` with
    ``(x0, y0) = origin_xy_m = (tx, ty) · size · res`` in the map frame.
    """

    tx: int
    ty: int
    origin_xy_m: tuple[float, float]
    resolution_m: float
    cells: np.ndarray


# One entry per update call: (t, index of the processed step it follows, odometry since it).
Call = tuple[float, int, Pose]


class LiveMap:
    """What the viewers were last sent, and what has changed since.

    The live map is the best particle's hits plus the shared free layer; the
    engine passes both in on every call, with the best particle's hit map id.
    """

    def __init__(self, resolution_m: float, tile_size_cells: int) -> None:
        self.resolution_m = resolution_m
        self.tile_size_cells = tile_size_cells
        # Tile keys and the hits' and free layer's signatures of the tiles last sent.
        self._sent_keys = _NOTHING
        self._sent_hits = _NOTHING
        self._sent_free = _NOTHING
        self._path: list[int] = []  # particle index per processed step of the path last sent

    # ------------------------------------------------------------------- tiles

    def changed_tiles(self, hits: TiledMaps, hit_id: int, free: TiledMaps) -> list[ChangedTile]:
        """Tiles of the live map whose content differs from what the last call sent.

        A tile's content is identified by (slot, version) in the hit tiles and in
        the free layer, so a switch of the best particle costs a comparison of
        integer arrays and sends exactly the tiles in which the two maps differ.
        """
        hit_keys, hit_sigs = hits.tile_signatures(hit_id)
        free_keys, free_sigs = free.tile_signatures(0)
        keys = np.union1d(hit_keys, free_keys)
        hit_now = np.full(keys.size, -1, dtype=np.int64)
        hit_now[np.searchsorted(keys, hit_keys)] = hit_sigs
        free_now = np.full(keys.size, -1, dtype=np.int64)
        free_now[np.searchsorted(keys, free_keys)] = free_sigs
        sent_keys = self._sent_keys
        at = np.minimum(np.searchsorted(sent_keys, keys), max(sent_keys.size - 1, 0))
        if sent_keys.size:
            known = sent_keys[at] == keys
            same = known & (self._sent_hits[at] == hit_now) & (self._sent_free[at] == free_now)
        else:
            same = np.zeros(keys.size, dtype=bool)
        gone = np.setdiff1d(sent_keys, keys, assume_unique=True)  # now unknown
        self._sent_keys, self._sent_hits, self._sent_free = keys, hit_now, free_now
        changed = np.union1d(keys[~same], gone)
        tx, ty = unpack_tile_keys(changed)
        return self._render(hits, hit_id, free, list(zip(tx.tolist(), ty.tolist(), strict=True)))

    def all_tiles(self, hits: TiledMaps, hit_id: int, free: TiledMaps) -> list[ChangedTile]:
        """Every tile of the live map (for a viewer that connects mid-run)."""
        keys = hits.tiles_of(hit_id).keys() | free.tiles_of(0).keys()
        return self._render(hits, hit_id, free, sorted(keys))

    def resend_all_tiles(self) -> None:
        """Send every tile the viewers have again on the next call: the free layer was
        replaced, and a new layer numbers its tiles afresh, so signatures say nothing (a
        tile only the old free space knew becomes unknown)."""
        never = np.full(self._sent_keys.size, _NEVER_SENT, dtype=np.int64)
        self._sent_hits, self._sent_free = never, never

    def _render(
        self, hits: TiledMaps, hit_id: int, free: TiledMaps, keys: list[tuple[int, int]]
    ) -> list[ChangedTile]:
        """Display cells of tiles of the live map (hits + free layer), rows-down."""
        if not keys:
            return []
        level = np.stack([hits.tile(hit_id, tx, ty) for tx, ty in keys])
        level += np.stack([free.tile(0, tx, ty) for tx, ty in keys])
        cells = display_bytes(level)[:, ::-1]
        size_m = self.tile_size_cells * self.resolution_m
        return [
            ChangedTile(
                tx=tx,
                ty=ty,
                origin_xy_m=(tx * size_m, ty * size_m),
                resolution_m=self.resolution_m,
                cells=np.ascontiguousarray(cells[i]),
            )
            for i, (tx, ty) in enumerate(keys)
        ]

    # -------------------------------------------------------------------- path

    def revised_path(
        self,
        history: AncestryTrajectories,
        best: int,
        calls: list[Call],
        call_steps: list[int],
    ) -> tuple[int, np.ndarray]:
        """(first call, rows t, x, y, theta) of the best particle's path, one row per update
        call from the first that differs from the path last sent; ``call_steps`` is the
        processed step of each call, for bisecting."""
        first_step = history.revise(best, self._path)
        first_call = min(bisect.bisect_left(call_steps, first_step), len(calls) - 1)
        base = call_steps[first_call]
        poses = history.poses_at(self._path, base)
        rows = []
        for t, k, since in calls[first_call:]:
            pose = compose(Pose(*poses[k - base]), since)
            rows.append((t, pose.x, pose.y, pose.theta))
        return first_call, np.array(rows, dtype=np.float64).reshape(-1, 4)
