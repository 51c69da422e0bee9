"""Occupancy maps in log-odds, stored as square tiles shared copy-on-write between particles.

Why tiles: a Rao-Blackwellized particle filter gives every particle its own
map (Probabilistic Robotics, ch. 13). Copying whole grids on every resampling
is what makes naive implementations slow and memory hungry. Here a map is a
table of *references* to tiles in one shared pool:

* a tile (``tile_size_cells`` x ``tile_size_cells`` float32 log-odds) is
  created only when something is written into it; every unobserved tile is
  the same all-zero tile (slot 0), so unknown space costs nothing;
* resampling copies the small reference tables, never cells;
* a write into a tile referenced by more than one map first copies that tile
  for the writing map (copy-on-write), so one particle's update never changes
  another particle's map.

The reference table of each map is the leaf level of a quadtree whose root
grows in any direction: when a write falls outside the root square, a new
root twice as large is made with the old root as one of its four quadrants
(the student project's ``extend_map``). Because every leaf sits at the same
depth, the tree is stored in its implicit form, a dense ``(maps, side, side)``
array of tile slots, so that finding a cell is two array reads (slot, then cell).

Reading and writing cells, and moving tiles between maps when resampling, run as
compiled loops (``kernels.tiles``); ``add_numpy`` and ``reorder_numpy`` are the same
in numpy, the reference the tests compare them with.

Coordinates: cell ``(ix, iy)`` covers ``[ix, ix + 1) x [iy, iy + 1)`` times
``resolution_m`` in the map frame (x right, y up). Tile ``(tx, ty)`` holds the
cells ``tx * T ≤ ix < (tx + 1) * T`` and likewise for y; inside a tile, the
array is indexed ``[iy - ty * T, ix - tx * T]`` (rows *up*; exports flip to
rows-down).
"""

from __future__ import annotations

import numpy as np

from backend.slam.kernels import tiles as tile_kernels

UNKNOWN_SLOT = 0
"""The pool slot of the shared all-zero tile that stands for every unobserved tile."""


def sorted_unique(values: np.ndarray) -> np.ndarray:
    """The distinct values, ascending (np.unique, but several times faster on small int arrays)."""
    ordered = np.sort(values, axis=None)
    if ordered.size == 0:
        return ordered
    keep = np.empty(ordered.size, dtype=bool)
    keep[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=keep[1:])
    return ordered[keep]


def flat_array(values: np.ndarray | float, shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """``values`` broadcast to ``shape``, flat, contiguous and writeable, as the kernels take
    them (one compiled version for every caller); no copy when they already are."""
    values = np.asarray(values, dtype=dtype)
    if values.shape != shape:
        values = np.broadcast_to(values, shape)
    flat = values.reshape(-1)
    return flat if flat.flags.c_contiguous and flat.flags.writeable else np.array(flat)


_TILE_BIAS = 1 << 23


def pack_tile_keys(tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
    """One sortable int64 per tile coordinate pair (ascending in tx, then ty)."""
    return ((np.asarray(tx, dtype=np.int64) + _TILE_BIAS) << 24) | (
        np.asarray(ty, dtype=np.int64) + _TILE_BIAS
    )


def unpack_tile_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`pack_tile_keys`."""
    keys = np.asarray(keys, dtype=np.int64)
    return (keys >> 24) - _TILE_BIAS, (keys & ((1 << 24) - 1)) - _TILE_BIAS


class TiledMaps:
    """``map_count`` log-odds maps over one pool of copy-on-write tiles.

    In the particle filter, map ``i`` belongs to particle ``i``; in single-map
    mode there is one map that every particle looks into.
    """

    def __init__(
        self,
        map_count: int,
        resolution_m: float,
        tile_size_cells: int = 32,
        log_odds_min: float = -10.0,
        log_odds_max: float = 10.0,
    ) -> None:
        if map_count < 1:
            raise ValueError("map_count must be at least 1")
        if tile_size_cells < 2 or tile_size_cells & (tile_size_cells - 1):
            raise ValueError("tile_size_cells must be a power of two ≥ 2")
        if resolution_m <= 0:
            raise ValueError("resolution_m must be positive")
        self.resolution_m = float(resolution_m)
        self.tile_size_cells = tile_size_cells
        self._shift = tile_size_cells.bit_length() - 1
        self.log_odds_min = log_odds_min
        self.log_odds_max = log_odds_max
        # The quadtree root: a square of `side` x `side` tiles whose lower-left tile is `origin_tile`.
        self._side = 1
        self._origin_tile = np.zeros(2, dtype=np.int64)  # (tx, ty) of index [.., 0, 0]
        self._index = np.zeros((map_count, 1, 1), dtype=np.int32)  # [map, ty - ty0, tx - tx0]
        # The rows and columns of the index that any map has written: the doubling root is up
        # to four times the map's extent in each direction, and resampling and change tracking
        # need to look only here, so their cost follows the mapped area, not the root's.
        self._used_rows = slice(0, 0)
        self._used_cols = slice(0, 0)
        # The tiles [ty - ty0, tx - tx0] where maps may hold different slots: everywhere else
        # every map references the same tile, which resampling leaves as it is. Maps diverge
        # only where they were written since their lineages last met (near the robot), so
        # resampling looks at those tiles only.
        self._differ = np.zeros((1, 1), dtype=bool)
        # The pool of tiles; slot 0 is the unknown tile and is never written.
        self._pool = np.zeros((8, tile_size_cells, tile_size_cells), dtype=np.float32)
        self._refcount = np.zeros(8, dtype=np.int64)
        self._version = np.zeros(8, dtype=np.int64)  # bumped on every write, for change tracking
        self._free_slots = np.arange(7, 0, -1, dtype=np.int64)  # a stack; the top is the end
        self._free_count = 7

    # ----------------------------------------------------------------- geometry

    @property
    def map_count(self) -> int:
        return int(self._index.shape[0])

    @property
    def depth(self) -> int:
        """Quadtree depth: the root square is ``2 ** depth`` tiles wide."""
        return self._side.bit_length() - 1

    @property
    def tile_bounds(self) -> tuple[int, int, int, int]:
        """The root square as ``(tx_min, ty_min, tx_end, ty_end)`` in tile coordinates (end exclusive)."""
        tx0, ty0 = (int(v) for v in self._origin_tile)
        return tx0, ty0, tx0 + self._side, ty0 + self._side

    def cell_of(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return integer cell indices of map-frame points."""
        ix = np.floor(np.asarray(x_m) / self.resolution_m).astype(np.int64)
        iy = np.floor(np.asarray(y_m) / self.resolution_m).astype(np.int64)
        return ix, iy

    def cover(self, tx_min: int, ty_min: int, tx_max: int, ty_max: int) -> None:
        """Grow the root as a write into tiles ``tx_min … tx_max`` x ``ty_min … ty_max``
        would (see :meth:`add`), without writing."""
        self._grow_to(tx_min, ty_min, tx_max, ty_max)

    def _grow_to(self, tx_min: int, ty_min: int, tx_max: int, ty_max: int) -> None:
        """Double the root towards the given tiles until it contains them (all maps alike)."""
        while True:
            tx0, ty0, tx1, ty1 = self.tile_bounds
            if tx_min >= tx0 and ty_min >= ty0 and tx_max < tx1 and ty_max < ty1:
                return
            side = self._side
            # Grow towards the side that is out of bounds; the old root becomes one quadrant.
            shift_x = side if tx_min < tx0 else 0
            shift_y = side if ty_min < ty0 else 0
            grown = np.zeros((self.map_count, 2 * side, 2 * side), dtype=np.int32)
            grown[:, shift_y : shift_y + side, shift_x : shift_x + side] = self._index
            self._index = grown
            differ = np.zeros((2 * side, 2 * side), dtype=bool)
            differ[shift_y : shift_y + side, shift_x : shift_x + side] = self._differ
            self._differ = differ
            self._origin_tile -= (shift_x, shift_y)
            rows, cols = self._used_rows, self._used_cols
            self._used_rows = slice(rows.start + shift_y, rows.stop + shift_y)
            self._used_cols = slice(cols.start + shift_x, cols.stop + shift_x)
            self._side = 2 * side

    # ------------------------------------------------------------------ reading

    def _slots_at(self, map_ids: np.ndarray, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
        """Slots of tiles (UNKNOWN_SLOT outside the root square)."""
        side = self._side
        c = tx - int(self._origin_tile[0])
        r = ty - int(self._origin_tile[1])
        if c.size and c.min() >= 0 and r.min() >= 0 and c.max() < side and r.max() < side:
            return self._index.reshape(-1)[(map_ids * side + r) * side + c]  # all inside: fast path
        inside = (c >= 0) & (c < side) & (r >= 0) & (r < side)
        flat = (map_ids * side + np.clip(r, 0, side - 1)) * side + np.clip(c, 0, side - 1)
        return self._index.reshape(-1)[flat] * inside

    def lookup(self, map_ids: np.ndarray, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        """Log-odds of cells ``(ix, iy)`` in maps ``map_ids`` (arrays broadcast together)."""
        shape = np.broadcast_shapes(np.shape(map_ids), np.shape(ix), np.shape(iy))
        flat = (flat_array(a, shape, np.int64) for a in (map_ids, ix, iy))
        return tile_kernels.lookup(*self.tables(), *flat).reshape(shape)

    def tables(self) -> tuple[np.ndarray, np.ndarray, int, int, int]:
        """``(index, pool, tx0, ty0, shift)``: the map as the compiled kernels read it
        (``backend.slam.kernels.tiles``); views, not copies."""
        tx0, ty0 = (int(v) for v in self._origin_tile)
        return self._index, self._pool, tx0, ty0, self._shift

    # ------------------------------------------------------------------ writing

    def add(
        self,
        map_ids: np.ndarray,
        ix: np.ndarray,
        iy: np.ndarray,
        delta: float | np.ndarray,
        cells_unique: bool = False,
    ) -> None:
        """Add ``delta`` to the log-odds of cells (repeated cells add up), then clamp.

        Tiles that the writing map shares with another map are copied first.
        ``cells_unique=True`` promises that no (map, cell) repeats (it changes nothing
        here; :meth:`add_numpy` writes faster with it). Compiled loops
        (``kernels.tiles``); :meth:`add_numpy` is the same in numpy.
        """
        shape = np.broadcast_shapes(np.shape(map_ids), np.shape(ix), np.shape(iy), np.shape(delta))
        map_ids, ix, iy = (flat_array(a, shape, np.int64) for a in (map_ids, ix, iy))
        delta_b = flat_array(delta, shape, np.float32)
        if ix.size == 0:
            return
        shift = self._shift
        tx_min, ty_min, tx_max, ty_max = tile_kernels.tile_box(ix, iy, shift)
        self._grow_to(tx_min, ty_min, tx_max, ty_max)
        tx0, ty0 = (int(v) for v in self._origin_tile)
        self._mark_used_box(ty_min - ty0, ty_max - ty0, tx_min - tx0, tx_max - tx0)
        cell_slots = np.empty(ix.size, dtype=np.int64)
        done = 0
        while True:
            done, self._free_count = tile_kernels.assign_slots(
                self._index, self._refcount, self._pool, self._free_slots, self._free_count,
                tx0, ty0, shift, map_ids, ix, iy, cell_slots, done, self._differ,
            )  # fmt: skip
            if done == ix.size:
                break
            self._grow_pool()
        tile_kernels.add_to_cells(
            self._pool, self._version, shift, cell_slots, ix, iy, delta_b,
            float(self.log_odds_min), float(self.log_odds_max),
        )  # fmt: skip

    def add_numpy(
        self,
        map_ids: np.ndarray,
        ix: np.ndarray,
        iy: np.ndarray,
        delta: float | np.ndarray,
        cells_unique: bool = False,
    ) -> None:
        """:meth:`add` in numpy (the reference the tests compare the kernels with): the
        tiles written, copied where shared, then every cell at once.

        ``cells_unique=True`` promises that no (map, cell) repeats (a faster write).
        """
        map_ids, ix, iy, delta_b = np.broadcast_arrays(
            np.asarray(map_ids, dtype=np.int64), ix, iy, np.asarray(delta, dtype=np.float32)
        )
        map_ids, ix, iy, delta_b = (a.ravel() for a in (map_ids, ix, iy, delta_b))
        if ix.size == 0:
            return
        shift, mask = self._shift, self.tile_size_cells - 1
        tx, ty = ix >> shift, iy >> shift
        self._grow_to(int(tx.min()), int(ty.min()), int(tx.max()), int(ty.max()))
        r = ty - self._origin_tile[1]
        c = tx - self._origin_tile[0]
        side = self._side
        key = (map_ids * side + r) * side + c
        unique_keys = sorted_unique(key)
        inverse = np.searchsorted(unique_keys, key)
        u_map, rest = np.divmod(unique_keys, side * side)
        u_r, u_c = np.divmod(rest, side)
        self._mark_used(u_r, u_c)
        if self.map_count > 1:
            self._differ[u_r, u_c] = True  # a write may give one map a tile of its own
        slots = self._index[u_map, u_r, u_c].astype(np.int64)
        must_copy = (slots == UNKNOWN_SLOT) | (self._refcount[slots] > 1)
        if must_copy.any():
            old = slots[must_copy]
            new = self._allocate(old.size)
            self._pool[new] = self._pool[old]
            self._refcount[new] = 1
            shared = old[old != UNKNOWN_SLOT]
            np.subtract.at(self._refcount, shared, 1)
            self._release(shared[self._refcount[shared] == 0])
            slots[must_copy] = new
            self._index[u_map[must_copy], u_r[must_copy], u_c[must_copy]] = new
        cell_slots = slots[inverse]
        cy, cx = iy & mask, ix & mask
        flat_pool = self._pool.reshape(-1)
        size = self.tile_size_cells
        flat = (cell_slots * size + cy) * size + cx
        if cells_unique:
            flat_pool[flat] += delta_b
        else:
            np.add.at(flat_pool, flat, delta_b)
        flat_pool[flat] = np.clip(flat_pool[flat], self.log_odds_min, self.log_odds_max)
        self._version[slots] += 1

    def _mark_used(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Widen the written part of the index to include these (root-relative) tiles."""
        self._mark_used_box(int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max()))

    def _mark_used_box(self, row_min: int, row_max: int, col_min: int, col_max: int) -> None:
        """:meth:`_mark_used` for the tiles of a box (root-relative, inclusive)."""
        rows_used, cols_used = self._used_rows, self._used_cols
        r0, r1 = row_min, row_max + 1
        c0, c1 = col_min, col_max + 1
        if rows_used.stop > rows_used.start:
            r0, r1 = min(r0, rows_used.start), max(r1, rows_used.stop)
            c0, c1 = min(c0, cols_used.start), max(c1, cols_used.stop)
        self._used_rows, self._used_cols = slice(r0, r1), slice(c0, c1)

    def _allocate(self, count: int) -> np.ndarray:
        """Slots for ``count`` new tiles (contents undefined: callers copy into them)."""
        while self._free_count < count:
            self._grow_pool()
        self._free_count -= count
        return self._free_slots[self._free_count : self._free_count + count].copy()

    def _grow_pool(self) -> None:
        """Double the pool; the new slots go on the free stack."""
        capacity = self._pool.shape[0]
        self._pool = np.concatenate([self._pool, np.empty_like(self._pool)])
        self._refcount = np.concatenate([self._refcount, np.zeros(capacity, dtype=np.int64)])
        self._version = np.concatenate([self._version, np.zeros(capacity, dtype=np.int64)])
        self._release(np.arange(2 * capacity - 1, capacity - 1, -1, dtype=np.int64))

    def _release(self, slots: np.ndarray) -> None:
        slots = sorted_unique(slots)
        end = self._free_count + slots.size
        if end > self._free_slots.size:
            grown = np.empty(max(end, 2 * self._free_slots.size), dtype=np.int64)
            grown[: self._free_count] = self._free_slots[: self._free_count]
            self._free_slots = grown
        self._free_slots[self._free_count : end] = slots
        self._free_count = end

    def set_tiles(self, map_id: int, tx: np.ndarray, ty: np.ndarray, cells: np.ndarray) -> None:
        """Write whole tiles ``cells`` ``(K, size, size)`` (rows up) at ``(tx, ty)`` of one map
        that has none of them yet: one copy per tile instead of one write per cell. The
        root must already contain them (:meth:`cover`)."""
        tx, ty = np.asarray(tx, dtype=np.int64), np.asarray(ty, dtype=np.int64)
        if tx.size == 0:
            return
        r = ty - self._origin_tile[1]
        c = tx - self._origin_tile[0]
        side = self._side
        if r.min() < 0 or c.min() < 0 or r.max() >= side or c.max() >= side:
            raise ValueError("set_tiles writes only inside the root; cover() the tiles first")
        if np.any(self._index[map_id, r, c] != UNKNOWN_SLOT):
            raise ValueError("set_tiles writes only tiles the map does not have yet")
        self._mark_used(r, c)
        if self.map_count > 1:
            self._differ[r, c] = True
        slots = self._allocate(tx.size)
        self._pool[slots] = np.clip(cells, self.log_odds_min, self.log_odds_max)
        self._refcount[slots] = 1
        self._version[slots] += 1
        self._index[map_id, r, c] = slots

    # --------------------------------------------------------------- resampling

    def reorder(self, parents: np.ndarray) -> None:
        """Make map ``i`` a reference copy of map ``parents[i]`` (resampling); no cell is copied.

        Only the tiles where maps differ move; reference counts change by what moved
        (a compiled loop, ``kernels.tiles``; :meth:`reorder_numpy` is the same in numpy)."""
        used_rows, used_cols = self._used_rows, self._used_cols
        rows, cols = np.nonzero(self._differ[used_rows, used_cols])
        if rows.size == 0:
            return  # every map holds the same tiles
        rows, cols = rows + used_rows.start, cols + used_cols.start
        parents = np.asarray(parents, dtype=np.int64)
        released = tile_kernels.reorder_tiles(
            self._index, self._refcount, self._differ, rows, cols, parents
        )
        self._release(released)

    def reorder_numpy(self, parents: np.ndarray) -> None:
        """:meth:`reorder` in numpy (the reference the tests compare the kernel with)."""
        used_rows, used_cols = self._used_rows, self._used_cols
        rows, cols = np.nonzero(self._differ[used_rows, used_cols])
        if rows.size == 0:
            return  # every map holds the same tiles
        rows, cols = rows + used_rows.start, cols + used_cols.start
        before = self._index[:, rows, cols]
        after = before[np.asarray(parents)]
        self._index[:, rows, cols] = after
        self._recount(before, after)
        same = np.all(after == after[:1], axis=0)
        self._differ[rows[same], cols[same]] = False

    def share(self, source: int) -> None:
        """Make every map a reference copy of map ``source`` (the first scan, before particles differ)."""
        self.reorder(np.full(self.map_count, source, dtype=np.int64))

    def _recount(self, before: np.ndarray, after: np.ndarray) -> None:
        """Reference counts after the slots ``before`` were replaced by ``after``; the tiles
        no map references any more go back to the pool."""
        size = self._pool.shape[0]
        change = np.bincount(after.ravel(), minlength=size) - np.bincount(
            before.ravel(), minlength=size
        )
        change[UNKNOWN_SLOT] = 0
        changed = np.flatnonzero(change)
        self._refcount[changed] += change[changed]
        self._release(changed[self._refcount[changed] == 0])

    # --------------------------------------------------------- whole-map access

    def tiles_of(self, map_id: int) -> dict[tuple[int, int], tuple[int, int]]:
        """The observed tiles of one map: ``{(tx, ty): (slot, version)}``.

        Two maps hold the same tile content exactly when slot and version agree,
        which makes "what changed" a comparison of small integers.
        """
        rows, cols, slots = self._observed(map_id)
        tx = cols + int(self._origin_tile[0])
        ty = rows + int(self._origin_tile[1])
        versions = self._version[slots]
        return {
            (int(a), int(b)): (int(s), int(v))
            for a, b, s, v in zip(tx, ty, slots, versions, strict=True)
        }

    def tile_signatures(self, map_id: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`tiles_of` as arrays, for the live view's change tracking at every step.

        Returns ``keys``, the packed tile coordinates ``(tx + 2**23) << 24 | (ty + 2**23)``
        in ascending order (so ascending ``(tx, ty)``), and ``signatures``,
        ``slot << 32 | version``, equal for two maps exactly when the tile content is.
        """
        rows, cols, slots32 = self._observed(map_id)
        slots = slots32.astype(np.int64)
        tx = cols.astype(np.int64) + int(self._origin_tile[0])
        ty = rows.astype(np.int64) + int(self._origin_tile[1])
        keys = pack_tile_keys(tx, ty)
        order = np.argsort(keys)
        return keys[order], ((slots << 32) | self._version[slots])[order]

    def signature_grid(self, map_id: int) -> tuple[int, int, np.ndarray]:
        """:meth:`tile_signatures` as a grid over the written part of the index: ``(tx0, ty0,
        grid)`` with ``grid[ty - ty0, tx - tx0]`` the signature, -1 where unobserved; cheaper
        to compare at every step than sorted keys."""
        rows, cols = self._used_rows, self._used_cols
        slots = self._index[map_id, rows, cols].astype(np.int64)
        grid = np.where(slots != UNKNOWN_SLOT, (slots << 32) | self._version[slots], -1)
        return int(self._origin_tile[0]) + cols.start, int(self._origin_tile[1]) + rows.start, grid

    def _observed(self, map_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Root-relative rows, columns and slots of one map's observed tiles (row-major)."""
        used = self._index[map_id, self._used_rows, self._used_cols]
        rows, cols = np.nonzero(used)
        slots = used[rows, cols]
        return rows + self._used_rows.start, cols + self._used_cols.start, slots

    def tile_cells(self, map_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tx, ty, cells)`` of one map's observed tiles; ``cells`` ``(K, size, size)`` is a
        copy, rows up."""
        rows, cols, slots = self._observed(map_id)
        tx = cols.astype(np.int64) + int(self._origin_tile[0])
        ty = rows.astype(np.int64) + int(self._origin_tile[1])
        return tx, ty, self._pool[slots]

    def tiles_at(self, map_id: int, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
        """Copies ``(K, size, size)`` (rows up) of one map's tiles at ``(tx, ty)``, all zeros
        where unobserved."""
        tx, ty = np.asarray(tx, dtype=np.int64), np.asarray(ty, dtype=np.int64)
        slots = self._slots_at(np.full(tx.shape, map_id, dtype=np.int64), tx, ty)
        return self._pool[slots]

    def tile(self, map_id: int, tx: int, ty: int) -> np.ndarray:
        """A read-only view of one tile (rows up), all zeros if unobserved."""
        c = tx - int(self._origin_tile[0])
        r = ty - int(self._origin_tile[1])
        inside = 0 <= c < self._side and 0 <= r < self._side
        view = self._pool[int(self._index[map_id, r, c]) if inside else UNKNOWN_SLOT]
        view.flags.writeable = False
        return view

    def cell_bounds(self, map_id: int) -> tuple[int, int, int, int] | None:
        """``(ix_min, iy_min, ix_end, iy_end)`` of the observed tiles of one map, or None."""
        tiles = self.tiles_of(map_id)
        if not tiles:
            return None
        t = self.tile_size_cells
        txs = [k[0] for k in tiles]
        tys = [k[1] for k in tiles]
        return min(txs) * t, min(tys) * t, (max(txs) + 1) * t, (max(tys) + 1) * t

    def dense(self, map_id: int, bounds: tuple[int, int, int, int]) -> np.ndarray:
        """Log-odds over cells ``bounds = (ix_min, iy_min, ix_end, iy_end)``, rows up.

        Bounds on tile edges (as :meth:`cell_bounds` gives them) are copied tile by tile
        rather than looked up cell by cell: the same values, several times faster."""
        ix0, iy0, ix1, iy1 = bounds
        size = self.tile_size_cells
        if ix1 > ix0 and iy1 > iy0 and not any(b % size for b in bounds):
            ty, tx = np.mgrid[iy0 // size : iy1 // size, ix0 // size : ix1 // size]
            slots = self._slots_at(np.full(tx.size, map_id, dtype=np.int64), tx.ravel(), ty.ravel())
            tiles = self._pool[slots].reshape(*tx.shape, size, size)
            return tiles.transpose(0, 2, 1, 3).reshape(iy1 - iy0, ix1 - ix0)
        iy, ix = np.mgrid[iy0:iy1, ix0:ix1]
        return self.lookup(np.array(map_id), ix, iy)

    # ------------------------------------------------------------------ memory

    def unique_tile_count(self) -> int:
        """Tiles actually stored (shared tiles counted once), without the unknown tile."""
        return int(np.count_nonzero(self._refcount))

    def memory_bytes(self) -> int:
        """Bytes of all unique tiles plus every map's reference table."""
        tile_bytes = self.tile_size_cells**2 * self._pool.itemsize
        return self.unique_tile_count() * tile_bytes + self._index.nbytes

    def memory_bytes_per_map(self) -> float:
        """The benchmark's memory per particle: unique tiles and tables divided by the map count."""
        return self.memory_bytes() / self.map_count
