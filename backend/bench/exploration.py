"""Exploration: how fast the frontier explorer maps each bundled world, against wall-following.

``run(quick)`` returns a Markdown section for BENCHMARKS.md. For every bundled world and
seed, the simulated EV3 (36 IR beams, 0.7 m) runs with 100 particles in the loop:

* ``explore`` until it finishes by itself (no reachable frontier left) or a scan cap;
  reported: its scans, the coverage of the final (downloadable) map, the scans it needed
  for 95 %, ATE and map precision as in the SLAM section, the moves that ended at a wall,
  and scans per second (filter plus planning) over the first and the last tenth of the run;
* ``wall-follow`` from the same start with the same seeds, for its coverage at explore's
  scan count and the scans it needs for 95 % (within a cap).

Coverage is the service's figure (``backend.sim.coverage``, docs/formats.md), sampled
every ``COVERAGE_EVERY`` scans on the live map for the 95 % crossing. A last run drives
wall-following for ``LONG_RUN_SCANS`` scans through the large maze and compares the
filter's scans per second over the last tenth with the first: a scan late in a long run
should cost what an early one did.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from backend.bench.slam_accuracy import (
    PRECISION_RADIUS_M,
    TARGET_ATE_M,
    align_se2,
    ate_m,
    map_precision,
)
from backend.explore.registry import make_policy
from backend.explore.slam_view import SlamView
from backend.links.sim_link import open_sim_link
from backend.sim.coverage import ReachableFloor, coverage, reachable_floor
from backend.sim.world import BUNDLED_WORLDS_DIR, World, load_world
from backend.slam.engine import SlamEngine
from backend.slam.pose import Pose
from backend.slam.settings import SlamSettings

PARTICLES = 100
COVERAGE_EVERY = 10  # scans between two coverage samples of the live map, after the first
EVERY_SCAN_UNTIL = 300  # ... few hundred, sampled at every scan (small worlds fill in fast)
COVERAGE_GOAL = 0.95
TARGET_COVERAGE = 0.97
TARGET_BUMPS_PER_100_SCANS = 1.0
TARGET_LATE_SPEED_SHARE = 0.8
EXPLORE_CAP_SCANS = 6000
WALL_FOLLOW_CAP_SCANS = 4000  # wall-following that has not reached 95 % by then: 'not reached'
LONG_RUN_SCANS = 10000
LONG_RUN_WORLD = "large_maze"
WORLD_FRAME = Pose(0.0, 0.0, 0.0)


@dataclass
class ExplorationRun:
    """One run of a policy with SLAM in the loop; the map and the path are in the world frame."""

    scans: int
    finished: bool  # the policy said it was done (not the scan cap)
    coverage: float  # of the settled map, as the downloads hold it
    scans_to_goal: int | None  # first sampled scan with coverage >= COVERAGE_GOAL
    coverage_at: dict[int, float]  # sampled coverage by scan count
    ate_m: float
    precision: float
    bumps: int
    first_tenth_scans_per_s: float
    last_tenth_scans_per_s: float


def explore_world(
    world: World,
    floor: ReachableFloor,
    policy_name: str,
    seed: int,
    max_scans: int,
    stop_at_goal: bool = False,
) -> ExplorationRun:
    """Run ``policy_name`` with the filter in the loop, starting at the world's start pose."""
    link = open_sim_link(world, sensor_kind="ir", seed=seed)
    settings = SlamSettings.for_sensor(link.sensor, particles=PARTICLES, seed=seed)
    engine = SlamEngine(link.sensor, settings, start_pose=world.start)
    policy = make_policy(policy_name, link.sensor, link.robot, finish_when_idle=True)
    truths: list[tuple[float, float]] = []
    scan_seconds: list[float] = []
    coverage_at: dict[int, float] = {}
    scans_to_goal: int | None = None
    finished = False
    for scan in range(1, max_scans + 1):
        started = time.perf_counter()
        observation = link.scan()
        estimate = engine.update(observation)
        actions = policy.decide(observation, SlamView.of(engine, estimate))
        for action in actions or []:
            action.apply(link)
        scan_seconds.append(time.perf_counter() - started)
        if observation.truth is not None:
            truths.append((observation.truth[0], observation.truth[1]))
        if scan <= EVERY_SCAN_UNTIL or scan % COVERAGE_EVERY == 0 or actions is None:
            share = coverage(floor, engine.best_map(rebuild=False), WORLD_FRAME)
            coverage_at[scan] = share
            if scans_to_goal is None and share >= COVERAGE_GOAL:
                scans_to_goal = scan
                if stop_at_goal:
                    break
        if actions is None:
            finished = True
            break
    scans = len(scan_seconds)
    engine.settle_free_space()
    grid = engine.best_map()
    path = grid.trajectory[:, 1:3]
    truth = np.array(truths)
    tenth = max(1, scans // 10)
    return ExplorationRun(
        scans=scans,
        finished=finished,
        coverage=coverage(floor, grid, WORLD_FRAME),
        scans_to_goal=scans_to_goal,
        coverage_at=coverage_at,
        ate_m=ate_m(path, truth),
        precision=map_precision(grid, world, WORLD_FRAME, align_se2(path, truth)),
        bumps=link.bumps,
        first_tenth_scans_per_s=tenth / sum(scan_seconds[:tenth]),
        last_tenth_scans_per_s=tenth / sum(scan_seconds[-tenth:]),
    )


def coverage_after(run: ExplorationRun, scans: int) -> float:
    """The run's last sampled coverage at or before ``scans`` (NaN before the first sample)."""
    sampled = [share for at, share in sorted(run.coverage_at.items()) if at <= scans]
    return sampled[-1] if sampled else math.nan


def long_run_speed(scans: int) -> tuple[float, float]:
    """Filter-only scans per second over the first and the last tenth of a long run."""
    world = load_world(BUNDLED_WORLDS_DIR / f"{LONG_RUN_WORLD}.yaml")
    link = open_sim_link(world, sensor_kind="ir", seed=1)
    settings = SlamSettings.for_sensor(link.sensor, particles=PARTICLES, seed=1)
    engine = SlamEngine(link.sensor, settings, start_pose=world.start)
    policy = make_policy("wall-follow", link.sensor, link.robot)
    seconds: list[float] = []
    for _ in range(scans):
        observation = link.scan()
        started = time.perf_counter()
        engine.update(observation)
        seconds.append(time.perf_counter() - started)
        for action in policy.decide(observation, None) or []:
            action.apply(link)
    tenth = max(1, scans // 10)
    return tenth / sum(seconds[:tenth]), tenth / sum(seconds[-tenth:])


def _bundled_worlds(quick: bool) -> list[str]:
    if quick:
        return ["arena"]
    return sorted(path.stem for path in BUNDLED_WORLDS_DIR.glob("*.yaml"))


def run(quick: bool = False) -> str:
    worlds = _bundled_worlds(quick)
    seeds = [1] if quick else [1, 2, 3]
    explore_cap = 400 if quick else EXPLORE_CAP_SCANS
    follow_cap = 400 if quick else WALL_FOLLOW_CAP_SCANS
    lines = [
        "## Exploration",
        "",
        f"The simulated EV3 (36 IR beams, 0.7 m) with {PARTICLES} particles in the loop, "
        f"{len(seeds)} seed(s) per world, starting at the world's start pose. `explore` runs "
        f"until it finishes by itself (cap {explore_cap} scans); wall-following from the same "
        f"start runs until {100 * COVERAGE_GOAL:.0f} % coverage (cap {follow_cap} scans). "
        "Coverage: the share of the floor the robot can reach that the map marks known "
        f"(docs/formats.md), sampled at every scan up to {EVERY_SCAN_UNTIL}, then every "
        f"{COVERAGE_EVERY}; the final one is the "
        "settled map's, as the downloads hold it. ATE after SE(2) alignment; precision: "
        f"occupied cells within {100 * PRECISION_RADIUS_M:.0f} cm of a true wall, the map moved "
        "by the same alignment. Scans/s "
        "count the filter and the planning, over the first and the last tenth of each run.",
        "",
        "| world | explore: scans to finish | finished | coverage | scans to 95 % | "
        "ATE (cm) | precision | bumps per 100 scans | scans/s first, last tenth | "
        "wall-follow: coverage at explore's scans | scans to 95 % | explore / wall-follow "
        "scans to 95 % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    verdicts: list[str] = []
    for world_name in worlds:
        world = load_world(BUNDLED_WORLDS_DIR / f"{world_name}.yaml")
        floor = reachable_floor(world, open_sim_link(world).robot.radius_m)
        explored = [explore_world(world, floor, "explore", s, explore_cap) for s in seeds]
        followed = [
            explore_world(world, floor, "wall-follow", s, follow_cap, stop_at_goal=True)
            for s in seeds
        ]
        print(f"  explore {world_name}: done", file=sys.stderr, flush=True)
        row = _world_row(world_name, explored, followed)
        lines.append(row.line)
        verdicts.append(row.verdict)
    lines += ["", "Targets per world:", "", *verdicts]
    first, last = long_run_speed(400 if quick else LONG_RUN_SCANS)
    scans = 400 if quick else LONG_RUN_SCANS
    lines += [
        "",
        f"A {scans}-scan wall-following run through `{LONG_RUN_WORLD}` (filter only): "
        f"{first:.0f} scans/s over the first tenth, {last:.0f} over the last "
        f"({last / first:.2f} of the first; target at least {TARGET_LATE_SPEED_SHARE}).",
    ]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class _Row:
    line: str
    verdict: str


def _world_row(name: str, explored: list[ExplorationRun], followed: list[ExplorationRun]) -> _Row:
    def mean(values: list[float]) -> float:
        finite = [v for v in values if math.isfinite(v)]
        return statistics.mean(finite) if finite else math.nan

    def scans_to_goal(runs: list[ExplorationRun]) -> float:
        reached = [r.scans_to_goal for r in runs]
        return math.nan if None in reached else statistics.mean(float(v) for v in reached if v)

    explore_scans = mean([r.scans for r in explored])
    explore_goal = scans_to_goal(explored)
    follow_goal = scans_to_goal(followed)
    ratio = explore_goal / follow_goal if math.isfinite(follow_goal) else math.nan
    bumps_per_100 = 100 * sum(r.bumps for r in explored) / sum(r.scans for r in explored)
    coverage_final = min(r.coverage for r in explored)
    follow_at = mean([coverage_after(f, e.scans) for e, f in zip(explored, followed, strict=True)])
    ate = mean([r.ate_m for r in explored])
    finished = sum(r.finished for r in explored)
    line = (
        f"| {name} | {explore_scans:.0f} | {finished}/{len(explored)} | "
        f"{100 * coverage_final:.1f} % (worst) | {_count(explore_goal)} | {100 * ate:.1f} | "
        f"{mean([r.precision for r in explored]):.3f} | {bumps_per_100:.2f} | "
        f"{mean([r.first_tenth_scans_per_s for r in explored]):.0f}, "
        f"{mean([r.last_tenth_scans_per_s for r in explored]):.0f} | "
        f"{100 * follow_at:.1f} % | {_count(follow_goal)} | "
        f"{'—' if not math.isfinite(ratio) else f'{ratio:.2f}'} |"
    )
    met = {
        "finishes": finished == len(explored),
        f"coverage >= {100 * TARGET_COVERAGE:.0f} %": coverage_final >= TARGET_COVERAGE,
        # where wall-following never gets there, explore need only get there itself
        "at most half wall-following's scans to 95 %": (
            ratio <= 0.5 if math.isfinite(ratio) else math.isfinite(explore_goal)
        ),
        f"ATE <= {100 * TARGET_ATE_M:.0f} cm": ate <= TARGET_ATE_M,
        "at most 1 bump per 100 scans": bumps_per_100 <= TARGET_BUMPS_PER_100_SCANS,
    }
    verdict = f"- {name}: " + "; ".join(
        f"{what} {'yes' if ok else 'NO'}" for what, ok in met.items()
    )
    return _Row(line, verdict)


def _count(value: float) -> str:
    return "not reached" if not math.isfinite(value) else f"{value:.0f}"
