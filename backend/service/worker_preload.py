"""What the forkserver of the session workers loads before it forks any (``session_worker``):
the worker's code with the engine, and the engine's numba kernels compiled or loaded from
their on-disk cache, so that a new worker starts with both in place (about 1.5 s and 0.45 s
here otherwise) and the workers share those pages."""

from __future__ import annotations

import logging

from backend.service import session_worker  # noqa: F401  (imported for the workers)
from backend.slam.kernels import warm_up

try:
    warm_up()
except Exception:  # a worker compiles what it needs then; the forkserver must not fail
    logging.getLogger(__name__).warning("the kernels could not be warmed up", exc_info=True)
