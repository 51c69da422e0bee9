"""Small PNG pictures of session maps for the sessions panel, cached by what they show.

A thumbnail is the map reduced to at most ``THUMBNAIL_SIDE_PX`` on its longest side, in
three shades as the map files draw them: grey unknown, white free, black occupied. It is
cropped to the cells the map knows. Reducing keeps thin walls: a block of cells is black
if any cell in it is occupied, else white if any is free, else grey.

The pictures come from a map in one of three forms: the live view's tiles (cells
``round(254 · p(occupied))``, 255 unknown; occupied from 0.65 on, every other cell seen
free), a snapshot's ``map.npy`` (0 free, 100 occupied, -1 unknown) or a world's walls. :class:`Thumbnails` keeps the last picture of each session
with the key it was made for (the session's steps, snapshot time and so on), so a panel
that asks again and again gets the same bytes until the map changes.
"""

from __future__ import annotations

import hashlib
import io
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np
from PIL import Image

from backend.export.map_files import NPY_FREE, NPY_OCCUPIED, PGM_UNKNOWN

THUMBNAIL_SIDE_PX = 160  # the longest side of a thumbnail, at most
CACHED_THUMBNAILS = 256  # sessions whose last thumbnail is kept (about 10 KB each)
UNKNOWN, FREE, OCCUPIED = -1, 0, 1  # the classes a thumbnail draws
SHADES = {UNKNOWN: PGM_UNKNOWN, FREE: 255, OCCUPIED: 0}  # as map.png: grey, white, black
# A live tile cell is round(254 · p(occupied)), 255 unknown. Occupied from map.yaml's
# occupied_thresh (0.65) on, as the dashboard draws it (tile_cache.ts); every other cell
# seen is drawn free: a few scans leave the free space short of free_thresh, and the
# dashboard shows it light too.
TILE_UNKNOWN = 255
TILE_OCCUPIED_FROM = math.ceil(254 * 0.65)


@dataclass(frozen=True)
class Thumbnail:
    png: bytes
    etag: str  # a quoted entity tag of the bytes, for If-None-Match


def classes_of_tiles(tiles: dict[tuple[int, int], np.ndarray], tile_size: int) -> np.ndarray:
    """The classes (rows-down, int8) of a live view's tiles laid side by side; tile (tx, ty)
    covers columns tx·S… and, the map's +y being up, the rows from the top down to ty·S."""
    if not tiles:
        return np.full((0, 0), UNKNOWN, dtype=np.int8)
    txs = [tx for tx, _ in tiles]
    tys = [ty for _, ty in tiles]
    tx0, ty1 = min(txs), max(tys)
    rows = (ty1 - min(tys) + 1) * tile_size
    cols = (max(txs) - tx0 + 1) * tile_size
    cells = np.full((rows, cols), TILE_UNKNOWN, dtype=np.uint8)
    for (tx, ty), tile in tiles.items():
        top, left = (ty1 - ty) * tile_size, (tx - tx0) * tile_size
        cells[top : top + tile_size, left : left + tile_size] = tile
    classes = np.full(cells.shape, FREE, dtype=np.int8)
    classes[cells >= TILE_OCCUPIED_FROM] = OCCUPIED
    classes[cells == TILE_UNKNOWN] = UNKNOWN
    return classes


def classes_of_matrix(matrix: np.ndarray) -> np.ndarray:
    """The classes of a snapshot's ``map.npy`` (0 free, 100 occupied, -1 unknown)."""
    classes = np.full(matrix.shape, UNKNOWN, dtype=np.int8)
    classes[matrix == NPY_FREE] = FREE
    classes[matrix == NPY_OCCUPIED] = OCCUPIED
    return classes


def classes_of_walls(occupied: np.ndarray) -> np.ndarray:
    """A world's walls (True = wall, rows-down) as classes: walls occupied, the rest free."""
    return np.where(occupied, np.int8(OCCUPIED), np.int8(FREE))


def crop_to_known(classes: np.ndarray) -> np.ndarray:
    """The smallest rectangle that holds every known cell; empty when none is known."""
    known = classes != UNKNOWN
    rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
    if rows.size == 0:
        return classes[:0, :0]
    return classes[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]


def reduce_classes(classes: np.ndarray, side_px: int = THUMBNAIL_SIDE_PX) -> np.ndarray:
    """Blocks of ``k`` by ``k`` cells as one pixel, ``k`` the least that fits the longest side in
    ``side_px``: occupied if any cell is, else free if any is, else unknown."""
    rows, cols = classes.shape
    k = max(1, math.ceil(max(rows, cols) / side_px))
    if k == 1:
        return classes
    padded = np.full((math.ceil(rows / k) * k, math.ceil(cols / k) * k), UNKNOWN, dtype=np.int8)
    padded[:rows, :cols] = classes
    blocks = padded.reshape(padded.shape[0] // k, k, padded.shape[1] // k, k)
    out = np.full((blocks.shape[0], blocks.shape[2]), UNKNOWN, dtype=np.int8)
    out[(blocks == FREE).any(axis=(1, 3))] = FREE
    out[(blocks == OCCUPIED).any(axis=(1, 3))] = OCCUPIED
    return out


def thumbnail_png(classes: np.ndarray, side_px: int = THUMBNAIL_SIDE_PX) -> bytes:
    """The greyscale PNG of ``classes`` reduced to fit ``side_px`` (cropped to what is known
    first; a map that knows nothing gives one grey pixel)."""
    known = crop_to_known(classes)
    if known.size == 0:
        known = np.full((1, 1), UNKNOWN, dtype=np.int8)
    reduced = reduce_classes(known, side_px)
    shades = np.full(reduced.shape, SHADES[UNKNOWN], dtype=np.uint8)
    shades[reduced == FREE] = SHADES[FREE]
    shades[reduced == OCCUPIED] = SHADES[OCCUPIED]
    buffer = io.BytesIO()
    Image.fromarray(shades, mode="L").save(buffer, format="PNG")
    return buffer.getvalue()


class Thumbnails:
    """The last thumbnail of each session, kept with the key it was made for; bounded."""

    def __init__(self, capacity: int = CACHED_THUMBNAILS) -> None:
        self._capacity = capacity
        self._lock = threading.Lock()
        self._cache: OrderedDict[str, tuple[Hashable, Thumbnail]] = OrderedDict()

    def get(self, session_id: str, key: Hashable, render: Callable[[], bytes]) -> Thumbnail:
        """The thumbnail made for ``key``, or ``render()``'s, which is kept in its place."""
        with self._lock:
            kept = self._cache.get(session_id)
            if kept is not None and kept[0] == key:
                self._cache.move_to_end(session_id)
                return kept[1]
        png = render()  # outside the lock: other sessions' thumbnails need not wait
        thumbnail = Thumbnail(png, f'"{hashlib.blake2b(png, digest_size=8).hexdigest()}"')
        with self._lock:
            self._cache[session_id] = (key, thumbnail)
            self._cache.move_to_end(session_id)
            while len(self._cache) > self._capacity:
                self._cache.popitem(last=False)
        return thumbnail

    def forget(self, session_id: str) -> None:
        with self._lock:
            self._cache.pop(session_id, None)
