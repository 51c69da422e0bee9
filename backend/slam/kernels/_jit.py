"""The one way kernels are compiled here: no Python objects, cached on disk, no GIL."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(function: F) -> F:
    """``numba.njit(cache=True, nogil=True)``: compiled on the first call with each argument
    type (or loaded from the cache), then run without holding the GIL."""
    return cast(F, numba.njit(cache=True, nogil=True)(function))
