"""Compiled kernels for the engine's hot loops (numba), each beside the numpy it replaces.

The algorithm modules (``tile_map``, ``geometry``, ``likelihood_field``,
``occupancy_mapping``, ``wall_directions``, ``resampling``) say *what* is computed, vectorised in numpy where that reads well; where a
loop over particles x beams x cells ran at numpy's per-call overhead, they call one kernel
here instead, in one line. Each kernel module keeps the numpy version it replaces
(``*_numpy``): the tests check that both give the same result (bit for bit where the
arithmetic is the same; the wall fits sum in another order, to the last bits).

``tiles``
    reading and writing cells of the copy-on-write tile maps;
``likelihood``
    the nearest obstacle around each beam's end point (the likelihood field's window);
``rays``
    exact ray traversal, every cell a segment passes through, and the cells that rays which
    went through no wall clear;
``beams``
    beam end points for many poses, and the cells they end in, each once;
``walls``
    the straight walls of a scan (runs, split where they bend, line fits).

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
    from backend.slam.kernels import beams, likelihood, rays, tiles, walls

    for module in (tiles, likelihood, rays, beams, walls):
        module.warm_up()
    return time.perf_counter() - started
