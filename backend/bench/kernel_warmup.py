"""The compiled kernels' warm-up (backend/slam/kernels): what a fresh install pays once, and
what every later process pays to load them from numba's on-disk cache.

Each figure is one fresh Python process that imports numba and the kernels and calls
``warm_up()``, with ``NUMBA_CACHE_DIR`` pointing at a new, empty folder (the first run:
everything is compiled) and then at the same folder again (the cache is read). Neither
counts towards the engine's scans/s, which are measured in a process that has warmed up.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from backend.logs.datasets import REPO_ROOT

_MEASURE = (
    "import time; started = time.perf_counter(); "
    "from backend.slam.kernels import warm_up; warm_up(); "
    "print(time.perf_counter() - started)"
)


def warm_up_seconds() -> tuple[float, float]:
    """``(first run with an empty cache, a later run with the cache)``, in seconds."""
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold, cached = (_fresh_process(env) for _ in range(2))
    return cold, cached


def _fresh_process(env: dict[str, str]) -> float:
    done = subprocess.run(
        [sys.executable, "-c", _MEASURE],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    return float(done.stdout.strip().splitlines()[-1])


def lines() -> list[str]:
    """The paragraph for the SLAM engine section."""
    cold, cached = warm_up_seconds()
    return [
        f"Compiled kernels (numba, `backend/slam/kernels`): the first run of a fresh install "
        f"compiles them in {cold:.1f} s, once (numba's on-disk cache); every later process "
        f"loads them in {cached:.2f} s (each a fresh process importing numba and the kernels; "
        "not counted in the scans/s).",
    ]
