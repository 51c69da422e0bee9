"""How much of a service step holds the interpreter lock (GIL), and where its time goes.

A session's step (``SessionRun.step``: scan, log, engine update, live view, policy)
runs in a worker thread of the one server process. Threads help only for the part of
a step that runs without the GIL (the numba kernels are compiled ``nogil=True``); the
rest serialises every session on one core. Measured here, in one process:

- steps per second of one run alone, on one thread;
- the GIL share: a pure-Python spinner thread counts while the step loop runs beside
  it; the spinner can only count while the step loop does not hold the GIL, so
  ``1 - spins_with_steps / spins_alone`` is the share of wall time the steps hold it
  (on a machine with a second core free for the spinner);
- a cProfile of the steps: the functions with the most time of their own.
"""

from __future__ import annotations

import cProfile
import io
import pstats
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from backend.explore.registry import make_policy
from backend.links.sim_link import open_sim_link
from backend.service.session_run import SessionConfig, SessionRun, Source
from backend.service.session_state import SessionState
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world

WORLD = "labyrinth"
POLICY = "wall-follow"
PARTICLES = 100


def open_run(folder: Path, world_name: str = WORLD, seed: int = 0) -> SessionRun:
    """A run as the service opens it: a simulated world, the wall follower, 100 particles."""
    world = load_world(BUNDLED_WORLDS_DIR / f"{world_name}.yaml")
    link = open_sim_link(world, sensor_kind="ir", seed=seed)
    policy = make_policy(POLICY, link.sensor, link.robot)
    source = Source(link=link, policy=policy, world=world, world_id=world_name)
    config = SessionConfig(
        world_id=world_name, policy=POLICY, particles=PARTICLES, seed=seed, max_steps=10**6
    )
    return SessionRun("bench", config, source, folder / f"{world_name}-{seed}.jsonl")


def _steps_for(run: SessionRun, seconds: float) -> int:
    end = time.perf_counter() + seconds
    steps = 0
    while time.perf_counter() < end:
        run.step(SessionState.RUNNING)
        steps += 1
    return steps


def _spin(seconds: float) -> int:
    end = time.perf_counter() + seconds
    count = 0
    while time.perf_counter() < end:
        count += 1
    return count


def _spins_beside(run: SessionRun, seconds: float) -> tuple[int, int]:
    """(spins, steps) with the spinner and the step loop in two threads at once."""
    steps: list[int] = []
    worker = threading.Thread(target=lambda: steps.append(_steps_for(run, seconds)))
    worker.start()
    spins = _spin(seconds)
    worker.join()
    return spins, steps[0]


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section ``## Service step and the GIL``."""
    seconds = 2.0 if quick else 5.0
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory() as folder:
        session = open_run(Path(folder))
        _steps_for(session, 3.0)  # warm-up: JIT, the map's first tiles
        alone, spins_alone, beside, spins_beside = [], [], [], []
        for _ in range(repeats):  # interleaved, so that other load on the machine hits both
            alone.append(_steps_for(session, seconds) / seconds)
            spins_alone.append(_spin(seconds) / seconds)
            spins, steps = _spins_beside(session, seconds)
            spins_beside.append(spins / seconds)
            beside.append(steps / seconds)
        profiler = cProfile.Profile()
        profiler.enable()
        _steps_for(session, seconds)
        profiler.disable()
    held = 1 - statistics.median(spins_beside) / statistics.median(spins_alone)
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(15)
    lines = [
        "## Service step and the GIL",
        "",
        f"One `SessionRun` ({WORLD}, {POLICY}, {PARTICLES} particles) stepping on one thread; "
        f"medians of {repeats} x {seconds:.0f} s.",
        "",
        "| figure | value |",
        "|---|---|",
        f"| steps/s alone | {statistics.median(alone):.0f} |",
        f"| steps/s beside a pure-Python spinner thread | {statistics.median(beside):.0f} |",
        f"| share of wall time the steps hold the GIL | {100 * held:.0f} % |",
        "",
        "cProfile, by own time:",
        "",
        "```",
        *[line for line in out.getvalue().splitlines() if line.strip()][:30],
        "```",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(run(quick="--quick" in sys.argv))
