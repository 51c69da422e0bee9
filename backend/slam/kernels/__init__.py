"""Compiled kernels for the engine's hot loops (numba), each beside the numpy it replaces.

The algorithm modules (``tile_map``, ``likelihood_field``, ``occupancy_mapping``,
``resampling``) say *what* is computed, vectorised in numpy where that reads well; where a
loop over particles x beams x cells ran at numpy's per-call overhead, they call one kernel
here instead, in one line. Each kernel module keeps the numpy version it replaces
(``*_numpy``): the tests check that both give the same result (bit for bit where the
arithmetic is the same).

``tiles``
    reading and writing cells of the copy-on-write tile maps;
``likelihood``
    the nearest obstacle around each beam's end point (the likelihood field's window);
``rays``
    exact ray traversal, every cell a segment passes through.

Every kernel is ``@njit(cache=True, nogil=True)``: compiled once per install into
``__pycache__`` beside this package (or ``NUMBA_CACHE_DIR`` where that is read-only), and
run without the GIL, so that sessions in threads filter in parallel. ``warm_up()``
compiles (or loads) them all; ``python -m backend.slam.kernels`` does that and says how
long it took.
"""

from __future__ import annotations

import time


def warm_up() -> float:
    """Compile, or load from the on-disk cache, every kernel; returns the seconds it took."""
    started = time.perf_counter()
    from backend.slam.kernels import likelihood, rays, tiles

    for module in (tiles, likelihood, rays):
        module.warm_up()
    return time.perf_counter() - started
