"""Map hygiene for the live view: the tiles the viewers are sent lose lone dots and free rays.

The rules are ``map_hygiene``'s (the exports' too), applied to the cells as the dashboard
and the thumbnails draw them: occupied from p(occupied) 0.65 on (``OCCUPIED_FROM``, map
server's threshold), free every other observed cell, unknown 255; a cell is confirmed at
twice the mapper's occupied log-odds. A removed cell is sent as unknown (255). Only what
is sent is cleaned: the SLAM map, scan matching and the explorer keep the raw cells.

What is sent is one function of the live map, ``clean(map)``, whichever steps led there
(:func:`clean_tiles` works it out from scratch; a viewer that connects mid-run gets it), and
:class:`LiveHygiene` keeps it up to date at the cost of what changed:

* Each cell's flags (lone; thin, in the wall zone, anchored) depend on the cells within
  ``2k + 2`` (``halo``) of it. A step works them out again only for the tiles that a
  changed cell's class (occupied, free, unknown, confirmed) is that close to, on windows
  of those tiles with the halo around them. A new hit near a tile's border changes the
  neighbour's flags too, and the neighbour is sent again.
* Rule 2 is not local: a ray is known to be cut off only once it has been followed to
  its end. The live view bounds it: a piece of thin cells, or a ray's thin group, that
  spans more than ``RAY_EXTENT_CELLS`` (63) rows or columns stays. Then a step decides
  again only the pieces and groups within one cell of a cell whose flags changed, on the
  thin cells of the tiles within 64 cells of it (two tiles); every other piece is what
  it was.

Every cost is proportional to the tiles near what changed, never to the whole map; the
counts of the last update are in ``LiveHygiene.work``. numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from backend.slam.map_hygiene import (
    components,
    dilate,
    lone_occupied,
    near_wall,
    neighbour_pairs,
    ray_decisions,
    reach_cells,
    square_counts,
    thin_cells,
)
from backend.slam.occupancy_mapping import UNKNOWN_BYTE

OCCUPIED_FROM = math.ceil(254 * 0.65)  # display byte from which a cell is drawn occupied
RAY_EXTENT_CELLS = 63  # rule 2 follows a piece or a ray's thin group this far (two tiles)
_GROW_TILES = 4  # tiles of slack added on each side the canvas grows towards

# The bits of a cell's flags: rule 1's verdict, rule 2's flags (map_hygiene.thin_cells) and
# its verdicts (map_hygiene.ray_decisions).
LONE, THIN, ZONE, ANCHOR, CUT, REACH = 1, 2, 4, 8, 16, 32
_FLAGS = LONE | THIN | ZONE | ANCHOR  # worked out from the cells around
_RAY_INPUTS = THIN | ZONE | ANCHOR
_RAYS = CUT | REACH
_REMOVED = LONE | CUT | REACH

TileKey = tuple[int, int]


class LiveHygiene:
    """The live map's display cells and what the rules remove from them, kept up to date.

    Cells lie on a canvas over tile coordinates, rows up (row ``iy - ty0·S``, column
    ``ix - tx0·S``), as the tile maps hold them; outside it every cell is unknown.
    """

    def __init__(self, resolution_m: float, tile_size_cells: int) -> None:
        self.tile_size_cells = tile_size_cells
        self.k = reach_cells(resolution_m)
        self.halo = 2 * self.k + 2  # the flags of a cell depend on the classes this far away
        # Rule 2 reads the tiles this close to a change: every group it decides lies in them
        # or spans more than RAY_EXTENT_CELLS.
        self.ray_tiles = -(-(RAY_EXTENT_CELLS + 1) // tile_size_cells)
        self._tile0 = (0, 0)  # (tx, ty) of the canvas's first tile
        self._bytes = np.full((0, 0), UNKNOWN_BYTE, dtype=np.uint8)
        self._confirmed = np.zeros((0, 0), dtype=bool)
        self._flags = np.zeros((0, 0), dtype=np.uint8)  # LONE | THIN | … per cell
        # Scratch, false between updates: the cells whose flags changed.
        self._moved = np.zeros((0, 0), dtype=bool)
        # What the last update did: the tiles whose flags were worked out again and the cells
        # of their windows; the tiles whose thin cells rule 2 read, and those thin cells.
        self.work: dict[str, int] = {}

    # ------------------------------------------------------------------ public

    def update(self, keys: list[TileKey], cells: np.ndarray, confirmed: np.ndarray) -> set[TileKey]:
        """Take new display cells ``(n, S, S)`` uint8 rows up (with the confirmed cells) of
        tiles ``keys``; return the tiles whose removed cells changed."""
        self.work = {"flag_tiles": 0, "flag_cells": 0, "ray_tiles": 0, "ray_cells": 0}
        if not keys:
            return set()
        tx = np.array([key[0] for key in keys], dtype=np.int64)
        ty = np.array([key[1] for key in keys], dtype=np.int64)
        self._ensure(int(tx.min()), int(ty.min()), int(tx.max()), int(ty.max()))
        tr, tc = ty - self._tile0[1], tx - self._tile0[0]
        cells_at, confirmed_at = self._tiled(self._bytes), self._tiled(self._confirmed)
        before = _class_codes(cells_at[tr, :, tc, :], confirmed_at[tr, :, tc, :])
        cells_at[tr, :, tc, :] = cells
        confirmed_at[tr, :, tc, :] = confirmed
        changed = before != _class_codes(cells, confirmed)
        near = self._tiles_near(tr, tc, changed)
        if not near.any():
            return set()
        send = np.zeros_like(near)
        flagged = np.zeros_like(near)  # tiles with a cell whose flags changed
        marked = self._update_flags(near, send, flagged)
        self._update_rays(flagged, send)
        for at in marked:
            self._moved.reshape(-1)[at] = False
        rows, cols = np.nonzero(send)
        tx0, ty0 = self._tile0
        return set(zip((cols + tx0).tolist(), (rows + ty0).tolist(), strict=True))

    def cleaned(self, keys: list[TileKey]) -> np.ndarray:
        """``(n, S, S)`` uint8 rows up: the display cells of tiles ``keys``, removed cells unknown."""
        tr = np.array([key[1] for key in keys], dtype=np.int64) - self._tile0[1]
        tc = np.array([key[0] for key in keys], dtype=np.int64) - self._tile0[0]
        removed = (self._tiled(self._flags)[tr, :, tc, :] & _REMOVED) != 0
        cells = self._tiled(self._bytes)[tr, :, tc, :]
        cells[removed] = UNKNOWN_BYTE
        return cells

    def removed_counts(self) -> dict[str, int]:
        """Cells the rules remove now: lone occupied cells, ray cells (a pass over the whole
        canvas: for tests and measurements)."""
        return {
            "lone_occupied": int(np.count_nonzero(self._flags & LONE)),
            "free_rays": int(np.count_nonzero(self._flags & _RAYS)),
        }

    # ------------------------------------------------------------------ canvas

    def _ensure(self, tx_min: int, ty_min: int, tx_max: int, ty_max: int) -> None:
        """Grow the canvas to hold the given tiles (with slack on the sides it grows)."""
        size = self.tile_size_cells
        if self._bytes.size == 0:
            tx_lo, ty_lo = tx_min - _GROW_TILES, ty_min - _GROW_TILES
            tx_hi, ty_hi = tx_max + 1 + _GROW_TILES, ty_max + 1 + _GROW_TILES
        else:
            tx0, ty0 = self._tile0
            tx1 = tx0 + self._bytes.shape[1] // size
            ty1 = ty0 + self._bytes.shape[0] // size
            # A tile of unknown margin all round: windows and neighbours stay on the canvas.
            if tx_min > tx0 and ty_min > ty0 and tx_max < tx1 - 1 and ty_max < ty1 - 1:
                return
            tx_lo = tx0 if tx_min > tx0 else tx_min - _GROW_TILES
            ty_lo = ty0 if ty_min > ty0 else ty_min - _GROW_TILES
            tx_hi = tx1 if tx_max < tx1 - 1 else tx_max + 1 + _GROW_TILES
            ty_hi = ty1 if ty_max < ty1 - 1 else ty_max + 1 + _GROW_TILES
        shape = ((ty_hi - ty_lo) * size, (tx_hi - tx_lo) * size)
        r, c = (self._tile0[1] - ty_lo) * size, (self._tile0[0] - tx_lo) * size
        for name in ("_bytes", "_confirmed", "_flags", "_moved"):
            old = getattr(self, name)
            grown = np.full(shape, UNKNOWN_BYTE if name == "_bytes" else 0, dtype=old.dtype)
            grown[r : r + old.shape[0], c : c + old.shape[1]] = old
            setattr(self, name, grown)
        self._tile0 = (tx_lo, ty_lo)

    def _tiled(self, canvas: np.ndarray) -> np.ndarray:
        """A view of a canvas as [tile row, row, tile column, column]: ``[tr, :, tc, :]`` is a
        stack of tiles."""
        size = self.tile_size_cells
        return canvas.reshape(canvas.shape[0] // size, size, canvas.shape[1] // size, size)

    def _tiles_near(self, tr: np.ndarray, tc: np.ndarray, changed: np.ndarray) -> np.ndarray:
        """Per canvas tile: whether a cell of it may lie within ``halo`` of a ``changed`` cell
        (the tile of the change, and a neighbour when the change is that close to it)."""
        size, halo = self.tile_size_cells, self.halo
        ntr, ntc = self._bytes.shape[0] // size, self._bytes.shape[1] // size
        near = np.zeros((ntr + 2, ntc + 2), dtype=bool)  # a tile of margin each side
        hit = np.flatnonzero(changed.any(axis=(1, 2)))
        if hit.size and halo >= size:  # small tiles: every tile the halo may reach
            near[tr[hit] + 1, tc[hit] + 1] = True
            return dilate(near, -(-halo // size))[1:-1, 1:-1]
        if hit.size:
            # Per changed tile (m, 3): whether the tile before, the tile itself, the tile
            # after (halo < S) lies within the halo of a change, down the rows and across.
            by_row = _ends(np.asarray(changed[hit].any(axis=2)), halo)
            by_col = _ends(np.asarray(changed[hit].any(axis=1)), halo)
            pattern = by_row[:, :, None] & by_col[:, None, :]  # a corner: an overestimate
            m, dr, dc = np.nonzero(pattern)
            near[tr[hit][m] + dr, tc[hit][m] + dc] = True
        return near[1:-1, 1:-1]

    # ------------------------------------------------------------------- flags

    def _update_flags(
        self, near: np.ndarray, send: np.ndarray, flagged: np.ndarray
    ) -> list[np.ndarray]:
        """Work out the flags of the ``near`` tiles again, on a window with the halo around
        each group of neighbouring tiles. Marks the tiles whose removed cells changed in
        ``send``, those with a cell whose rule 2 flags changed in ``flagged``, and those
        cells in ``_moved``; returns the flat indices of the cells marked in ``_moved``."""
        size, halo = self.tile_size_cells, self.halo
        height, width = self._bytes.shape
        marked = []
        self.work["flag_tiles"] = int(np.count_nonzero(near))
        for ty_a, ty_b, tx_a, tx_b in _boxes(near):
            top, left = max(0, ty_a * size - halo), max(0, tx_a * size - halo)
            bottom = min(height, (ty_b + 1) * size + halo)
            right = min(width, (tx_b + 1) * size + halo)
            r0, c0 = ty_a * size, tx_a * size  # the inner box: the tiles, without the halo
            inner = (slice(r0, (ty_b + 1) * size), slice(c0, (tx_b + 1) * size))
            inner_width = inner[1].stop - c0
            cells = self._bytes[top:bottom, left:right]
            self.work["flag_cells"] += cells.size
            occupied = (cells >= OCCUPIED_FROM) & (cells != UNKNOWN_BYTE)
            counts = square_counts(occupied, self.k)
            lone = lone_occupied(occupied, self.k, self._confirmed[top:bottom, left:right], counts)
            thin = thin_cells(cells < OCCUPIED_FROM, near_wall(occupied, lone, self.k, counts))
            lone_inner = lone[r0 - top : inner[0].stop - top, c0 - left : inner[1].stop - left]
            fresh = lone_inner.astype(np.uint8)  # LONE is 1
            rows, cols = thin.rows - (r0 - top), thin.cols - (c0 - left)
            inside = (rows >= 0) & (rows < fresh.shape[0]) & (cols >= 0) & (cols < inner_width)
            fresh[rows[inside], cols[inside]] |= (
                THIN
                | thin.zone[inside].view(np.uint8) * np.uint8(ZONE)
                | thin.anchor[inside].view(np.uint8) * np.uint8(ANCHOR)
            )
            old = self._flags[inner]
            moved = (old ^ fresh) & _FLAGS
            kept = old & _RAYS
            fresh |= kept
            # A cell that is thin no more is in no ray (the others are decided again below).
            rays = np.flatnonzero(kept != 0)  # (flatnonzero is much faster on bool)
            lost = rays[(fresh.reshape(-1)[rays] & THIN) == 0]
            fresh.reshape(-1)[lost] &= np.uint8(~_RAYS & 0xFF)
            self._flags[inner] = fresh
            at = np.flatnonzero(moved != 0)
            what = moved.reshape(-1)[at]
            gone = np.concatenate([at[(what & LONE) != 0], lost])
            r, c = np.divmod(gone, inner_width)
            send[ty_a + r // size, tx_a + c // size] = True
            at = at[(what & _RAY_INPUTS) != 0]  # what rule 2 decides from
            if at.size == 0:
                continue
            r, c = np.divmod(at, inner_width)
            flagged[ty_a + r // size, tx_a + c // size] = True
            at = (r + r0) * width + (c + c0)
            self._moved.reshape(-1)[at] = True
            marked.append(at)
        return marked

    # -------------------------------------------------------------------- rays

    def _update_rays(self, flagged: np.ndarray, send: np.ndarray) -> None:
        """Decide rule 2 again for the pieces and groups with a cell within one of a ``_moved``
        one (touched), on the thin cells of the tiles within ``ray_tiles`` of a ``flagged``
        one; marks in ``send`` the tiles whose ray cells changed."""
        if not flagged.any():
            return
        size = self.tile_size_cells
        tr, tc = np.nonzero(dilate(flagged, self.ray_tiles))
        self.work["ray_tiles"] = int(tr.size)
        flags = self._tiled(self._flags)[tr, :, tc, :].reshape(-1)
        at = np.flatnonzero((flags & THIN) != 0)
        self.work["ray_cells"] = int(at.size)
        if at.size == 0:
            return
        values = flags[at]
        i, rest = np.divmod(at, size * size)
        r, c = np.divmod(rest, size)
        rows, cols = tr[i] * size + r, tc[i] * size + c
        old = (values & CUT) != 0, (values & REACH) != 0
        decisions = ray_decisions(
            rows,
            cols,
            (values & ZONE) != 0,
            (values & ANCHOR) != 0,
            RAY_EXTENT_CELLS,
            self._touched_at(rows, cols),
            old,
        )
        moved = (decisions.cut != old[0]) | (decisions.reach != old[1])
        if moved.any():
            fresh = (
                (values & _FLAGS)
                | (decisions.cut.view(np.uint8) << 4)
                | (decisions.reach.view(np.uint8) << 5)
            )
            self._flags[rows[moved], cols[moved]] = fresh[moved]
            send[tr[i[moved]], tc[i[moved]]] = True

    def _touched_at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Whether each cell lies within one cell of a cell whose flags changed (the cells are
        a tile or more away from the canvas's edge)."""
        width = self._moved.shape[1]
        offsets = (np.arange(-1, 2)[:, None] * width + np.arange(-1, 2)).ravel()
        return self._moved.reshape(-1)[(rows * width + cols)[:, None] + offsets].any(axis=1)


def clean_tiles(
    resolution_m: float,
    tile_size_cells: int,
    keys: list[TileKey],
    cells: np.ndarray,
    confirmed: np.ndarray,
) -> np.ndarray:
    """``clean(map)`` from scratch: the cleaned cells of every tile of a map (rows up)."""
    hygiene = LiveHygiene(resolution_m, tile_size_cells)
    hygiene.update(keys, cells, confirmed)
    return hygiene.cleaned(keys) if keys else cells


def _ends(lines: np.ndarray, halo: int) -> np.ndarray:
    """``(m, 3)`` from ``(m, S)`` (the lines of each tile with a change): a change within
    ``halo`` of the first line, anywhere, within ``halo`` of the last."""
    return np.stack(
        [lines[:, :halo].any(axis=1), lines.any(axis=1), lines[:, -halo:].any(axis=1)], axis=1
    )


def _class_codes(cells: np.ndarray, confirmed: np.ndarray) -> np.ndarray:
    """int8 per cell: 0 unknown, 1 free, 2 occupied, 3 occupied and confirmed."""
    occupied = (cells >= OCCUPIED_FROM) & (cells != UNKNOWN_BYTE)
    code = (cells != UNKNOWN_BYTE).astype(np.int8)
    code += occupied
    code += occupied & confirmed
    return code


def _boxes(tiles: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Boxes ``(ty_a, ty_b, tx_a, tx_b)`` (inclusive) that cover the true tiles of a tile
    grid: their bounding box when they fill a good part of it (the usual blob around the
    robot), else the boxes of the groups of 8-connected tiles."""
    ty, tx = np.nonzero(tiles)
    if ty.size == 0:
        return []
    box = (int(ty.min()), int(ty.max()), int(tx.min()), int(tx.max()))
    if (box[1] + 1 - box[0]) * (box[3] + 1 - box[2]) <= 2 * ty.size:
        return [box]
    a, b = neighbour_pairs(ty, tx)
    roots = components(ty.size, a, b)
    boxes = []
    for root in np.unique(roots).tolist():
        mine = roots == root
        boxes.append(
            (int(ty[mine].min()), int(ty[mine].max()), int(tx[mine].min()), int(tx[mine].max()))
        )
    return boxes
