"""Cost over a long run in the live service: a late scan must cost what an early one did,
and a pause must answer at once however long the run has been.

One session (wall-follow, 100 particles, speed 0: as fast as possible, no viewer)
runs in a server subprocess for ``SCANS`` scans. The benchmark reads its REST
record every POLL_S to time the scans, pauses it at a few run lengths (timing the
answer, and how long after it the final snapshot's files are in place), resumes it
once they are, and at the end stops the server while the session runs. Scans per
second count running time only (the pauses are left out), on the wall clock and on
the server's CPU clock: on a shared machine the second is the steadier measure of
what a scan costs (it includes the snapshots written in the background).

``python -m backend.bench.service_growth [--quick] [--scans N] [--world-image PNG]``
runs it alone; ``--world-image`` uploads a maze (1 cm per pixel) to run in instead
of the bundled world.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from backend.bench.server_process import Server, request, upload_world

WORLD = "large_maze"
SCANS = 10_000
PAUSE_SHARES = (0.1, 0.5, 1.0)  # pause when the run is this share of SCANS long
POLL_S = 0.1  # how often the session's record is read while it runs
FINAL_SNAPSHOT_LIMIT_S = 120.0  # waiting longer than this for the final files is a failure
SHUTDOWN_LIMIT_S = 120.0
SHUTDOWN_AFTER_S = 2.0  # the last stretch runs this long before the server is stopped
TARGET_RATE_SHARE = 0.8  # the last tenth's scans/s against the first tenth's
TARGET_PAUSE_S = 1.0
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Sample:
    wall_s: float  # time.monotonic()
    cpu_s: float  # the server process's CPU time (all its threads)
    scans: int


@dataclass(frozen=True)
class Pause:
    """One pause: at how many scans, how long its answer took, and when its files landed."""

    scans: int
    answer_s: float
    final_files_s: float  # from the pause request until the final files were in place
    state: str


@dataclass
class Run:
    """Samples per running stretch (between a start and a pause), the pauses, the shutdown."""

    world: str
    stretches: list[list[Sample]] = field(default_factory=list)
    pauses: list[Pause] = field(default_factory=list)
    shutdown_s: float = float("nan")  # stopping the server while the session runs
    shutdown_wrote_final: bool = False


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section ``## Service cost over a long run``."""
    scans = 2_000 if quick else SCANS
    with tempfile.TemporaryDirectory() as folder:
        result = _measure(Path(folder), scans, WORLD, None)
    return _report(result, scans)


def _measure(folder: Path, scans: int, world: str, world_image: Path | None) -> Run:
    server = Server(folder)
    base = server.base
    result = Run(world=world if world_image is None else world_image.stem)
    try:
        if world_image is not None:
            world = upload_world(base, world_image.read_bytes(), world_image.stem, 0.01)
        session_id = request(
            f"{base}/api/sessions",
            {
                "world_id": world,
                "policy": "wall-follow",
                "particles": 100,
                "seed": 1,
                "max_steps": 100_000,
                "speed": 0,
            },
        )["id"]
        record = f"{base}/api/sessions/{session_id}"
        control = f"{record}/control"
        map_dir = folder / "sessions" / session_id / "map"

        def sample(scans_now: int | None = None) -> Sample:
            wall_s, cpu_s = time.monotonic(), _cpu_seconds(server.pid)
            if scans_now is None:
                scans_now = int(request(record)["steps"])
            return Sample(wall_s, cpu_s, scans_now)

        for share in PAUSE_SHARES:
            until = round(share * scans)
            request(control, {"action": "start"})
            stretch = [sample()]
            while stretch[-1].scans < until:
                time.sleep(POLL_S)
                stretch.append(sample())
            asked_wall, asked = time.time(), sample(stretch[-1].scans)
            reply = request(control, {"action": "pause"}, timeout_s=FINAL_SNAPSHOT_LIMIT_S)
            answered = time.monotonic()
            # The loop stops after the step under way: the last sample has its count.
            stretch.append(Sample(asked.wall_s, asked.cpu_s, int(reply["steps"])))
            result.stretches.append(stretch)
            landed = _wait_for_final_files(record, map_dir, reply["steps"], asked_wall)
            result.pauses.append(
                Pause(
                    reply["steps"],
                    answered - asked.wall_s,
                    landed - asked.wall_s,
                    str(reply["state"]),
                )
            )
        # Then stop the server while the session runs: it must pause and write the final files.
        request(control, {"action": "start"})
        time.sleep(SHUTDOWN_AFTER_S)
        running = int(request(record)["steps"])
    finally:
        result.shutdown_s = server.stop(SHUTDOWN_LIMIT_S)
    result.shutdown_wrote_final = _final_files(map_dir, None, at_least=running)
    return result


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime + stime


def _wait_for_final_files(record: str, map_dir: Path, scans: int, asked_wall: float) -> float:
    """Wait until the paused run's snapshot is in place (its stats say ``scans``, it has the
    quadtree that only final snapshots carry, the record says when); the monotonic time."""
    deadline = time.monotonic() + FINAL_SNAPSHOT_LIMIT_S
    while time.monotonic() < deadline:
        saved_at = request(record)["snapshot_at"]
        if saved_at is not None and saved_at >= asked_wall and _final_files(map_dir, scans):
            return time.monotonic()
        time.sleep(0.02)
    raise RuntimeError(f"the final snapshot of the pause at {scans} scans did not land")


def _final_files(map_dir: Path, scans: int | None, at_least: int = 0) -> bool:
    """Whether ``map_dir`` holds a final snapshot (with the quadtree, which only final
    snapshots carry) of ``scans`` scans (None: of at least ``at_least``)."""
    try:
        stats = json.loads((map_dir / "stats.json").read_text())
    except (OSError, ValueError):
        return False
    saved = int(stats.get("steps", -1))
    right = saved == scans if scans is not None else saved >= at_least
    return right and (map_dir / "map_quadtree.pickle").is_file()


def _clock_at(stretch: list[Sample], scans: float, clock: str) -> float | None:
    """The ``clock`` ("wall_s" or "cpu_s") at which the stretch reached ``scans``, interpolated."""
    for a, b in itertools.pairwise(stretch):
        if a.scans <= scans <= b.scans and b.scans > a.scans:
            ta, tb = getattr(a, clock), getattr(b, clock)
            return float(ta + (tb - ta) * (scans - a.scans) / (b.scans - a.scans))
    return None


def _running_s(stretches: list[list[Sample]], start: float, end: float, clock: str) -> float:
    """Seconds on ``clock`` the run took from ``start`` to ``end`` scans, pauses left out."""
    total = 0.0
    for stretch in stretches:
        lo, hi = max(start, stretch[0].scans), min(end, stretch[-1].scans)
        if hi > lo:
            a, b = _clock_at(stretch, lo, clock), _clock_at(stretch, hi, clock)
            if a is not None and b is not None:
                total += b - a
    return total


def tenth_rates(stretches: list[list[Sample]], scans: int, clock: str) -> list[float]:
    """Scans per second of ``clock`` over each tenth of ``scans``."""
    rates = []
    for k in range(10):
        start, end = k * scans / 10, (k + 1) * scans / 10
        seconds = _running_s(stretches, start, end, clock)
        rates.append((end - start) / seconds if seconds > 0 else float("nan"))
    return rates


def _report(result: Run, scans: int) -> str:
    wall = tenth_rates(result.stretches, scans, "wall_s")
    cpu = tenth_rates(result.stretches, scans, "cpu_s")
    wall_share, cpu_share = wall[-1] / wall[0], cpu[-1] / cpu[0]
    worst_pause_s = max(p.answer_s for p in result.pauses)
    met = wall_share >= TARGET_RATE_SHARE and worst_pause_s <= TARGET_PAUSE_S
    lines = [
        "## Service cost over a long run",
        "",
        f"One simulated session on `{result.world}` (wall-follow, 100 particles, speed 0, no "
        f"viewer) for {scans:,} scans in a server subprocess, paused at "
        f"{', '.join(f'{p.scans:,}' for p in result.pauses)} scans and resumed once the "
        "final files were in place. Scans per second count running time only; per CPU "
        "second is of the server's CPU time, background snapshots included.",
        "",
        "| from scan | " + " | ".join(f"{k * scans // 10:,}" for k in range(10)) + " |",
        "|---|" + "---|" * 10,
        "| scans/s | " + " | ".join(f"{r:.0f}" for r in wall) + " |",
        "| scans per CPU second | " + " | ".join(f"{r:.0f}" for r in cpu) + " |",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| last tenth's scans/s against the first's | {100 * wall_share:.0f} % "
        f"(per CPU second {100 * cpu_share:.0f} %) | ≥ {100 * TARGET_RATE_SHARE:.0f} % |",
    ]
    for p in result.pauses:
        lines.append(
            f"| pause at {p.scans:,} scans: answer (state {p.state}); final files in place "
            f"| {1000 * p.answer_s:.0f} ms; {p.final_files_s:.1f} s | "
            f"answer ≤ {1000 * TARGET_PAUSE_S:.0f} ms |"
        )
    lines += [
        f"| graceful shutdown while running; final files written | {result.shutdown_s:.1f} s; "
        f"{'yes' if result.shutdown_wrote_final else 'NO'} | |",
        "",
        f"Targets {'met' if met else 'NOT met'}.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2,000 scans")
    parser.add_argument("--scans", type=int, default=None)
    parser.add_argument("--world", default=WORLD, help="a bundled world's id")
    parser.add_argument("--world-image", type=Path, default=None, help="a maze to upload")
    args = parser.parse_args()
    scans = args.scans or (2_000 if args.quick else SCANS)
    with tempfile.TemporaryDirectory() as folder:
        result = _measure(Path(folder), scans, args.world, args.world_image)
    print(_report(result, scans))


if __name__ == "__main__":
    main()
