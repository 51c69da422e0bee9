"""How fast ``SlamEngine.update`` runs, at 30 to 1,000 particles, beside the previous release.

The observations are recorded once (the wall-following policy in bundled worlds, the
simulated EV3's 36 IR beams, as ``slam_accuracy.record_sim_run``); then each tree is
measured in a fresh process on exactly those observations: one warm-up run (which also
loads the compiled kernels), then repeated runs, reported as medians, in scans per wall
second and per CPU second (the steadier figure on a shared machine). A scan's cost is the
whole filter step with its map updates; the live map's tiles, which the service asks for
once per viewer frame (``SlamEngine.changed_tiles``), are measured apart.

The previous release is commit 89fbf66, the last one before the numba kernels (numpy
only), extracted with ``git archive`` into a temporary folder and measured the same way
in the same run. Without git or that commit, its figure is quoted from BENCHMARKS.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from backend.logs.datasets import REPO_ROOT
from backend.sim.world import BUNDLED_WORLDS_DIR

PREVIOUS_RELEASE = "89fbf66"
PREVIOUS_QUOTED = "208 scans/s at 100 particles (BENCHMARKS.md of 2026-12-14, the same recording)"
PARTICLES = (30, 100, 300, 1000)
WORLDS = ("office", "labyrinth", "loops")
TARGETS = {100: 1000.0, 1000: 100.0}  # scans/s (issue 14)

# Run in a fresh process, in whichever tree PYTHONPATH names: only APIs both trees have.
_MEASURE = r"""
import json, statistics, sys, time
import numpy as np
from backend.slam.engine import SlamEngine
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose
from backend.slam.settings import SlamSettings

job = json.load(open(sys.argv[1]))
recordings = []
for rec in job["recordings"]:
    sensor = SensorGeometry.from_header(rec["sensor"])
    observations = [
        Observation(t, Pose(*odom), np.array(ranges, dtype=np.float64))
        for t, odom, ranges in zip(rec["t"], rec["odom"], rec["ranges"])
    ]
    recordings.append((sensor, observations))

def one_run(particles):
    wall = cpu = 0.0
    count = 0
    for sensor, observations in recordings:
        engine = SlamEngine(sensor, SlamSettings.for_sensor(sensor, particles=particles))
        wall_started, cpu_started = time.perf_counter(), time.process_time()
        for observation in observations:
            engine.update(observation)
        wall += time.perf_counter() - wall_started
        cpu += time.process_time() - cpu_started
        count += len(observations)
    return count / wall, count / cpu

def pull_ms(particles):
    # The tiles of one viewer frame: every 10th scan's pull, after a run's first tenth.
    times = []
    for sensor, observations in recordings:
        engine = SlamEngine(sensor, SlamSettings.for_sensor(sensor, particles=particles))
        for k, observation in enumerate(observations):
            engine.update(observation)
            if k % 10 == 9:
                started = time.process_time()
                engine.changed_tiles()
                if k >= len(observations) // 10:
                    times.append(time.process_time() - started)
    return 1000 * statistics.median(times) if times else None

results = {}
for particles in job["particles"]:
    one_run(particles)  # warm-up: kernels loaded, caches filled
    runs = [one_run(particles) for _ in range(job["repeats"])]
    results[particles] = {
        "wall": statistics.median(r[0] for r in runs),
        "cpu": statistics.median(r[1] for r in runs),
    }
    if job["pulls"] and hasattr(SlamEngine, "changed_tiles"):
        results[particles]["pull_ms"] = pull_ms(particles)
print(json.dumps(results))
"""


@dataclass(frozen=True)
class Figures:
    """One tree's medians at one particle count."""

    wall: float  # scans per wall-clock second
    cpu: float  # scans per CPU second of the process
    pull_ms: float | None = None  # one ``changed_tiles()`` call (a viewer frame), median


def recordings(worlds: Sequence[str], scans: int) -> list[dict[str, object]]:
    """Wall-following runs of ``scans`` scans in bundled worlds, as plain data (what both
    trees can read)."""
    from backend.bench.slam_accuracy import record_sim_run

    out: list[dict[str, object]] = []
    for world in worlds:
        sensor, observations, _ = record_sim_run(BUNDLED_WORLDS_DIR / f"{world}.yaml", scans, 0)
        out.append(
            {
                "world": world,
                "sensor": sensor.to_header(),
                "t": [float(o.t) for o in observations],
                "odom": [[float(v) for v in o.odom] for o in observations],
                "ranges": [
                    [None if not np.isfinite(r) else float(r) for r in o.ranges_m]
                    for o in observations
                ],
            }
        )
    return out


def measure(
    tree: Path,
    recorded: list[dict[str, object]],
    particles: Sequence[int],
    repeats: int,
    pulls: bool,
) -> dict[int, Figures]:
    """The figures of the engine in ``tree`` (a fresh process with PYTHONPATH there)."""
    with tempfile.TemporaryDirectory(prefix="engine-speed-") as folder:
        job = Path(folder) / "job.json"
        job.write_text(
            json.dumps(
                {
                    "recordings": recorded,
                    "particles": list(particles),
                    "repeats": repeats,
                    "pulls": pulls,
                }
            ),
            encoding="utf-8",
        )
        env = {**os.environ, "PYTHONPATH": str(tree)}
        done = subprocess.run(
            [sys.executable, "-c", _MEASURE, str(job)],
            cwd=tree,
            env=env,
            capture_output=True,
            text=True,
            check=True,
            timeout=3600,
        )
    raw = json.loads(done.stdout.strip().splitlines()[-1])
    return {int(n): Figures(**values) for n, values in raw.items()}


def previous_release_tree(folder: Path) -> Path | None:
    """The previous release's ``backend`` extracted into ``folder`` (``git archive``), or
    None without git or that commit (a copy of the repository without its history)."""
    try:
        archive = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "archive", "--format=tar", PREVIOUS_RELEASE, "backend"],
            capture_output=True,
            check=True,
            timeout=120,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    archive_path = folder / "previous.tar"
    archive_path.write_bytes(archive.stdout)
    with tarfile.open(archive_path) as tar:
        tar.extractall(folder, filter="data")
    return folder


def table(now: dict[int, Figures], before: dict[int, Figures] | None) -> list[str]:
    """The Markdown table: one row per particle count."""
    lines = [
        f"| particles | scans/s | per CPU second | previous release {PREVIOUS_RELEASE} "
        "(numpy), scans/s | per CPU second | speed-up (per CPU second) | tiles for one "
        "viewer frame (CPU ms) | target |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for particles, figures in sorted(now.items()):
        old = before.get(particles) if before is not None else None
        pull = f"{figures.pull_ms:.2f}" if figures.pull_ms is not None else "-"
        target = TARGETS.get(particles)
        lines.append(
            f"| {particles:,} | {figures.wall:,.0f} | {figures.cpu:,.0f} "
            f"| {_rate(old.wall if old else None)} | {_rate(old.cpu if old else None)} "
            f"| {f'{figures.cpu / old.cpu:.1f}x' if old else '-'} | {pull} "
            f"| {f'{target:,.0f}' if target else '-'} |"
        )
    return lines


def _rate(value: float | None) -> str:
    return "-" if value is None else f"{value:,.0f}"


def run(
    quick: bool = False,
    particles: Sequence[int] = PARTICLES,
    worlds: Sequence[str] | None = None,
    scans: int | None = None,
    compare: bool = True,
) -> str:
    """The ``## SLAM engine speed`` section of BENCHMARKS.md."""
    worlds = worlds if worlds is not None else (WORLDS[:1] if quick else WORLDS)
    scans = scans if scans is not None else (60 if quick else 300)
    repeats = 1 if quick else 5
    recorded = recordings(worlds, scans)
    now = measure(REPO_ROOT, recorded, particles, repeats, pulls=True)
    before: dict[int, Figures] | None = None
    note = ""
    if compare:
        with tempfile.TemporaryDirectory(prefix="previous-release-") as folder:
            tree = previous_release_tree(Path(folder))
            if tree is not None:
                before = measure(tree, recorded, particles, repeats, pulls=False)
    if before is None:
        note = f"The previous release could not be measured here; it gave {PREVIOUS_QUOTED}."
    about = "\n\n".join(p.strip() for p in (__doc__ or "").split("\n\n")[1:])
    lines = [
        "## SLAM engine speed",
        "",
        about,
        "",
        f"{scans} scans in each of {', '.join(f'`{w}`' for w in worlds)} (wall-following, "
        f"36 IR beams); medians of {repeats} run{'s' if repeats > 1 else ''} after a warm-up.",
        "",
        *table(now, before),
    ]
    if note:
        lines += ["", note]
    return "\n".join(lines) + "\n"
