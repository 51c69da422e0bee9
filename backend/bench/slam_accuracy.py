"""SLAM accuracy, speed and memory: simulated EV3 runs and the Intel Research Lab log.

``run(quick)`` returns a Markdown section for BENCHMARKS.md:

* **Simulated EV3** (36 IR beams, 0.7 m): runs recorded with the wall-following
  policy in the bundled worlds; dead reckoning, single-map mode and the RBPF
  with 30 and 100 particles side by side on the same recordings. ATE is the RMS
  position error of the final best trajectory after SE(2) alignment to the
  truth; map precision is the share of occupied cells within 5 cm of a true
  wall (the map placed at the true start pose, moved by the same alignment);
  coverage is the share of the floor the robot can reach (free cells at least
  its radius from a wall, connected to the start) that the map, placed at the
  true start pose, marks known: the live service's figure (docs/formats.md; 300
  scans do not visit every room, so it is below 1 even for a perfect map). Peak memory is what Python and numpy
  allocate during one run and its map export (tracemalloc, a separate run).
* **Intel Research Lab** (CARMEN, 910 scans of 180 beams): the FLASER poses of the
  corrected log are a reference from a well-tuned RBPF, not ground truth. We
  report ATE against it and the relative pose error between consecutive scans
  (Kümmerle et al. 2009), next to the raw odometry's (dead reckoning: the log's
  ODOM increments chained from the first scan; see the note under the table),
  for the full 180 beams and for an EV3-like cut (every 10th beam, ranges
  clipped to 2.5 m).
* **BreezySLAM exp1.dat** (682 beams, no ground truth; full mode only): scans per
  second of the RBPF with the laser defaults (30 particles, a scan filtered only
  after the laser update thresholds of ``settings.UPDATE_THRESHOLDS``, as
  GMapping's linearUpdate / angularUpdate), and a picture of its map. The Intel
  rows use the same thresholds (Intel's scans are far apart: they skip few).

Scans per second count only ``engine.update`` (the map rebuild for export is
separate), as medians over runs; machines are shared, so read them as ratios.
"""

from __future__ import annotations

import math
import statistics
import time
import tracemalloc
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from backend.bench import kernel_warmup
from backend.export.map_files import map_png_bytes, write_atomic
from backend.logs.datasets import BREEZY_EXP1, REPO_ROOT, datasets_dir
from backend.logs.datasets import INTEL_LOG as INTEL_LOG_NAME
from backend.sim.coverage import ReachableFloor, coverage, reachable_floor
from backend.sim.world import BUNDLED_WORLDS_DIR, World
from backend.slam.engine import SlamEngine
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.grid_map import OccupancyGrid
from backend.slam.loop_closure import LoopClosureSettings
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose, relative, wrap_angles
from backend.slam.settings import SlamSettings

INTEL_LOG = datasets_dir() / INTEL_LOG_NAME
BREEZY_LOG = datasets_dir() / BREEZY_EXP1
PRECISION_RADIUS_M = 0.05
FALSE_FREE_MARGIN_M = 0.02  # free cells further than this beyond the true floor are false
EXP1_PICTURE = REPO_ROOT / "docs" / "images" / "exp1_map.png"
ROBOT_RADIUS_M = RobotGeometry().radius_m  # the simulated EV3's, for the reachable floor


# ------------------------------------------------------------------ metrics


def align_se2(est_xy: np.ndarray, ref_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (2x2) and translation t minimising |R est + t - ref| (Umeyama, no scale)."""
    mu_e, mu_r = est_xy.mean(axis=0), ref_xy.mean(axis=0)
    h = (est_xy - mu_e).T @ (ref_xy - mu_r)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, d]) @ u.T
    return rotation, mu_r - rotation @ mu_e


def ate_m(est_xy: np.ndarray, ref_xy: np.ndarray) -> float:
    """Absolute trajectory error: RMS position error after SE(2) alignment."""
    rotation, shift = align_se2(est_xy, ref_xy)
    aligned = est_xy @ rotation.T + shift
    return float(np.sqrt(np.mean(np.sum((aligned - ref_xy) ** 2, axis=1))))


def rpe(est: np.ndarray, ref: np.ndarray, step: int = 1) -> tuple[float, float]:
    """Mean translational (m) and rotational (rad) error of relative motions i -> i + step."""

    def relative_motion(p: np.ndarray) -> np.ndarray:
        a, b = p[:-step], p[step:]
        c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
        dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        dth = wrap_angles(b[:, 2] - a[:, 2])
        return np.column_stack([c * dx + s * dy, -s * dx + c * dy, dth])

    e, r = relative_motion(est), relative_motion(ref)
    trans = np.hypot(e[:, 0] - r[:, 0], e[:, 1] - r[:, 1])
    rot = np.abs(wrap_angles(e[:, 2] - r[:, 2]))
    return float(trans.mean()), float(rot.mean())


# -------------------------------------------------------------------- runs


@dataclass
class RunResult:
    trajectory: np.ndarray  # (K, 4) t, x, y, theta in the map frame
    scans_per_second: float
    memory_per_particle_bytes: float
    engine: SlamEngine | None
    finish_seconds: float = 0.0  # the final path after the run (loop closure, if on)


def run_engine(
    sensor: SensorGeometry, settings: SlamSettings, observations: Sequence[Observation]
) -> RunResult:
    engine = SlamEngine(sensor, settings)
    started = time.perf_counter()
    for observation in observations:
        engine.update(observation)
    seconds = time.perf_counter() - started
    finish_started = time.perf_counter()
    trajectory = engine.best_trajectory()
    return RunResult(
        trajectory,
        len(observations) / seconds,
        engine.memory_bytes_per_particle(),
        engine,
        time.perf_counter() - finish_started,
    )


def peak_memory_bytes(
    sensor: SensorGeometry, settings: SlamSettings, observations: Sequence[Observation]
) -> float:
    """Peak memory that Python and numpy allocate during a run and its map export (tracemalloc).

    A separate, untimed run: tracing every allocation slows the filter down."""
    tracemalloc.start()
    try:
        engine = SlamEngine(sensor, settings)
        for observation in observations:
            engine.update(observation)
        engine.best_map()
        return float(tracemalloc.get_traced_memory()[1])
    finally:
        tracemalloc.stop()


def dead_reckoning(observations: Sequence[Observation]) -> RunResult:
    first = observations[0].odom
    rows = [(o.t, *relative(first, o.odom)) for o in observations]
    return RunResult(np.array(rows, dtype=np.float64), math.inf, 0.0, None)


VARIANTS: tuple[tuple[str, dict[str, object] | None], ...] = (
    ("dead reckoning", None),
    ("single map, 30 particles", {"mode": "single", "particles": 30}),
    ("RBPF, 30 particles", {"particles": 30}),
    ("RBPF, 100 particles", {"particles": 100}),
    (
        "RBPF, 100 particles + loop closure",
        {"particles": 100, "loop_closure": LoopClosureSettings()},
    ),
)


# ------------------------------------------------------------ simulated EV3


def record_sim_run(
    world_yaml: Path, steps: int, seed: int, sensor_kind: str = "ir"
) -> tuple[SensorGeometry, list[Observation], World]:
    """Drive the virtual EV3 with the wall-following policy; the observations carry the truth."""
    from backend.explore.policy import run_policy
    from backend.explore.registry import make_policy
    from backend.links.sim_link import open_sim_link
    from backend.sim.world import load_world

    world = load_world(world_yaml)
    link = open_sim_link(world, sensor_kind=sensor_kind, seed=seed)
    policy = make_policy("wall-follow", link.sensor, link.robot, finish_when_idle=True)
    observations: list[Observation] = []
    run_policy(link, policy, steps, on_observation=observations.append)
    return link.sensor, observations, world


def map_to_world(
    points_m: np.ndarray, start: Pose, alignment: tuple[np.ndarray, np.ndarray] | None
) -> np.ndarray:
    """Map-frame points ``(K, 2)`` placed at the true start pose, then moved by ``alignment``."""
    c, s = math.cos(start.theta), math.sin(start.theta)
    world_xy = np.column_stack(
        [
            start.x + c * points_m[:, 0] - s * points_m[:, 1],
            start.y + s * points_m[:, 0] + c * points_m[:, 1],
        ]
    )
    if alignment is not None:
        rotation, shift = alignment
        world_xy = world_xy @ rotation.T + shift
    return world_xy


def world_to_map(
    world_xy: np.ndarray, start: Pose, alignment: tuple[np.ndarray, np.ndarray] | None
) -> np.ndarray:
    """The inverse of :func:`map_to_world`."""
    if alignment is not None:
        rotation, shift = alignment
        world_xy = (world_xy - shift) @ rotation  # R^T (p - t), row-wise
    c, s = math.cos(start.theta), math.sin(start.theta)
    dx, dy = world_xy[:, 0] - start.x, world_xy[:, 1] - start.y
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def map_precision(
    grid: OccupancyGrid,
    world: World,
    start: Pose,
    alignment: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """Share of occupied map cells whose centre lies within PRECISION_RADIUS_M of a true wall.

    The map is placed at the true start pose and then moved by ``alignment``
    (the SE(2) alignment of the trajectory used for the ATE), so that a map
    that is right but turned by an early heading error is judged by its shape.
    Distances are from the cell centre to the nearest wall pixel's centre.
    """
    points = grid.occupied_points_m()
    if len(points) == 0:
        return float("nan")
    wx, wy = map_to_world(points, start, alignment).T
    occupied = np.asarray(world.occupied).astype(bool)
    distance_m = ndimage.distance_transform_edt(np.logical_not(occupied)) * world.resolution_m
    rows, cols = world.cell_of(wx, wy)
    inside = (rows >= 0) & (rows < occupied.shape[0]) & (cols >= 0) & (cols < occupied.shape[1])
    near = np.zeros(len(points), dtype=bool)
    near[inside] = distance_m[rows[inside], cols[inside]] <= PRECISION_RADIUS_M
    return float(near.mean())


def false_free_share(
    grid: OccupancyGrid,
    world: World,
    start: Pose,
    alignment: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """Share of the map's free cells that lie beyond the floor the robot can reach: more
    than FALSE_FREE_MARGIN_M from the true free space connected to the start (inside walls
    or behind them). Placed as for :func:`map_precision`."""
    points = grid.free_points_m()
    if len(points) == 0:
        return float("nan")
    occupied = np.asarray(world.occupied).astype(bool)
    labels, _ = ndimage.label(~occupied)
    start_row, start_col = world.cell_of(start.x, start.y)
    floor = labels == labels[int(start_row), int(start_col)]
    distance_m = ndimage.distance_transform_edt(~floor) * world.resolution_m
    wx, wy = map_to_world(points, start, alignment).T
    rows, cols = world.cell_of(wx, wy)
    inside = (rows >= 0) & (rows < occupied.shape[0]) & (cols >= 0) & (cols < occupied.shape[1])
    beyond = np.ones(len(points), dtype=bool)
    beyond[inside] = distance_m[rows[inside], cols[inside]] > FALSE_FREE_MARGIN_M
    return float(beyond.mean())


def map_coverage(
    grid: OccupancyGrid,
    world: World,
    start: Pose,
    alignment: tuple[np.ndarray, np.ndarray] | None = None,
    floor: ReachableFloor | None = None,
) -> float:
    """Share of the reachable floor that the map marks known (``backend.sim.coverage``).

    The map (built from the origin) is placed at the true start pose, then moved by
    ``alignment`` if given; ``floor`` is the world's reachable floor, if already made.
    """
    if floor is None:
        floor = reachable_floor(world, ROBOT_RADIUS_M)
    placement = start
    if alignment is not None:
        rotation, shift = alignment
        x, y = rotation @ np.array([start.x, start.y]) + shift
        turn = math.atan2(rotation[1, 0], rotation[0, 0])
        placement = Pose(float(x), float(y), start.theta + turn)
    return coverage(floor, grid, placement)


def sim_section(quick: bool) -> list[str]:
    worlds = ["labyrinth"] if quick else ["arena", "labyrinth", "loops", "office", "hexagon"]
    seeds = [1] if quick else [1, 2, 3]
    # The filter's own random seed moves the result about as much as a change of settings
    # does, so the full run filters every recording twice (seeds s and s + 10).
    offsets = [0] if quick else [0, 10]
    steps = 150 if quick else 300
    table: dict[str, dict[str, list[float]]] = {name: {} for name, _ in VARIANTS}
    per_world: dict[str, dict[str, list[float]]] = {}
    precision_per_world: dict[str, dict[str, list[float]]] = {}
    for world_name in worlds:
        for seed in seeds:
            sensor, observations, world = record_sim_run(
                BUNDLED_WORLDS_DIR / f"{world_name}.yaml", steps, seed
            )
            truth = np.array([o.truth for o in observations if o.truth is not None])
            if len(truth) != len(observations):
                raise RuntimeError("simulated observations must carry the truth")
            start = Pose(*truth[0])
            floor = reachable_floor(world, ROBOT_RADIUS_M)
            runs: list[tuple[str, int | None, dict[str, object] | None]] = [
                (name, filter_seed, overrides)
                for name, overrides in VARIANTS
                for filter_seed in ([None] if overrides is None else [seed + k for k in offsets])
            ]
            for name, filter_seed, overrides in runs:
                if overrides is None:
                    result = dead_reckoning(observations)
                else:
                    settings = replace(
                        SlamSettings.for_sensor(sensor),
                        seed=filter_seed,
                        **overrides,  # type: ignore[arg-type]
                    )
                    result = run_engine(sensor, settings, observations)
                traj = result.trajectory
                # The map frame is the first (true) pose: place the estimate in the world.
                world_xy = np.array([compose(start, Pose(x, y, th))[:2] for _, x, y, th in traj])
                row = table[name]
                ate = ate_m(world_xy, truth[:, :2])
                row.setdefault("ate", []).append(ate)
                per_world.setdefault(world_name, {}).setdefault(name, []).append(ate)
                if result.engine is not None:
                    alignment = align_se2(world_xy, truth[:, :2])
                    grid = result.engine.best_map()
                    near_walls = map_precision(grid, world, start, alignment)
                    row.setdefault("precision", []).append(near_walls)
                    precision_per_world.setdefault(world_name, {}).setdefault(name, []).append(
                        near_walls
                    )
                    # Not aligned: the figure the live service shows for such a run.
                    row.setdefault("coverage", []).append(
                        map_coverage(grid, world, start, floor=floor)
                    )
                    row.setdefault("sps", []).append(result.scans_per_second)
                    row.setdefault("finish", []).append(result.finish_seconds)
                    row.setdefault("mem", []).append(result.memory_per_particle_bytes)
                    if "peak" not in row:  # once per variant: tracing slows the run down
                        row["peak"] = [peak_memory_bytes(sensor, settings, observations)]
    lines = [
        f"### Simulated EV3 (36 IR beams, 0.7 m, 1 cm cells): {', '.join(worlds)}; "
        f"{len(seeds)} seed(s), {steps} wall-following scans each, "
        f"each filtered with {len(offsets)} filter seed(s)",
        "",
        "| variant | ATE mean (cm) | ATE worst (cm) | map precision (mean, worst) | "
        "coverage (mean) | scans/s (median) | map memory per particle (KiB) | peak memory (MiB) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, _ in VARIANTS:
        row = table[name]
        ates = row["ate"]
        precision = row.get("precision")
        precision_cell = (
            "—" if not precision else f"{statistics.mean(precision):.3f}, {min(precision):.3f}"
        )
        lines.append(
            f"| {name} | {100 * statistics.mean(ates):.1f} | {100 * max(ates):.1f} | "
            f"{precision_cell} | {_fmt(row.get('coverage'), '{:.3f}', statistics.mean)} | "
            f"{_fmt(row.get('sps'), '{:.0f}', statistics.median)} | "
            f"{_fmt(row.get('mem'), '{:.1f}', lambda v: statistics.mean(v) / 1024)} | "
            f"{_fmt(row.get('peak'), '{:.1f}', lambda v: max(v) / 2**20)} |"
        )
    lines += [
        "",
        "ATE mean (cm) per world:",
        "",
        "| world | " + " | ".join(name for name, _ in VARIANTS) + " |",
        "|---|" + "---|" * len(VARIANTS),
    ]
    for world_name, rows in per_world.items():
        cells = " | ".join(f"{100 * statistics.mean(rows[name]):.1f}" for name, _ in VARIANTS)
        lines.append(f"| {world_name} | {cells} |")
    closing = table[LOOP_CLOSURE_VARIANT].get("finish")
    if closing:
        lines += [
            "",
            f"Loop closure runs once, after the filter: {statistics.median(closing):.1f} s per "
            f"{steps}-scan run (median; the scans/s column counts the filter only).",
        ]
    for variant in (TARGET_VARIANT, LOOP_CLOSURE_VARIANT):
        lines += ["", *target_lines(per_world, precision_per_world, variant)]
    return lines


SONAR_WORLDS = ("arena", "labyrinth", "loops", "office", "hexagon", "round_hall", "cave")
SONAR_TARGET_ATE_SHARE_OF_DEAD_RECKONING = 0.5
SONAR_TARGET_PRECISION = 0.9
SONAR_TARGET_FALSE_FREE = 0.02


def sonar_section(quick: bool) -> list[str]:
    """The ultrasonic turret (a 30-degree cone, ``cone_model``) in every world: the RBPF at
    100 particles against dead reckoning, with the targets: ATE at most half of dead
    reckoning's, precision at least 0.9, false free space at most 2 %."""
    worlds = ["labyrinth"] if quick else list(SONAR_WORLDS)
    seeds = [1] if quick else [1, 2, 3]
    offsets = [0] if quick else [0, 10]
    steps = 150 if quick else 300
    lines = [
        f"### Simulated EV3 with the ultrasonic turret (36 cones of 30°, 2.55 m, 1 cm cells): "
        f"{len(seeds)} seed(s), {steps} wall-following scans each, each filtered with "
        f"{len(offsets)} filter seed(s), RBPF with 100 particles",
        "",
        "False free: the share of the map's free cells more than "
        f"{100 * FALSE_FREE_MARGIN_M:.0f} cm beyond the floor reachable from the start.",
        "",
        "| world | dead reckoning ATE mean (cm) | ATE mean (cm) | ATE worst (cm) | "
        "precision mean, worst | false free mean, worst | scans/s (median) | targets met |",
        "|---|---:|---:|---:|---|---|---:|---|",
    ]
    for world_name in worlds:
        dead, ates, precisions, false_free, speeds = [], [], [], [], []
        for seed in seeds:
            sensor, observations, world = record_sim_run(
                BUNDLED_WORLDS_DIR / f"{world_name}.yaml", steps, seed, sensor_kind="ultrasonic"
            )
            truth = np.array([o.truth for o in observations])
            start = Pose(*truth[0])
            dead_xy = in_world(start, dead_reckoning(observations).trajectory)
            dead.append(ate_m(dead_xy, truth[:, :2]))
            for offset in offsets:
                settings = SlamSettings.for_sensor(sensor, particles=100, seed=seed + offset)
                result = run_engine(sensor, settings, observations)
                assert result.engine is not None
                xy = in_world(start, result.trajectory)
                alignment = align_se2(xy, truth[:, :2])
                grid = result.engine.best_map()
                ates.append(ate_m(xy, truth[:, :2]))
                precisions.append(map_precision(grid, world, start, alignment))
                false_free.append(false_free_share(grid, world, start, alignment))
                speeds.append(result.scans_per_second)
        checks = (
            (
                "ATE",
                statistics.mean(ates)
                <= SONAR_TARGET_ATE_SHARE_OF_DEAD_RECKONING * statistics.mean(dead),
            ),
            ("precision", min(precisions) >= SONAR_TARGET_PRECISION),
            ("false free", max(false_free) <= SONAR_TARGET_FALSE_FREE),
        )
        missed = [name for name, ok in checks if not ok]
        lines.append(
            f"| {world_name} | {100 * statistics.mean(dead):.1f} | "
            f"{100 * statistics.mean(ates):.1f} | {100 * max(ates):.1f} | "
            f"{statistics.mean(precisions):.3f}, {min(precisions):.3f} | "
            f"{100 * statistics.mean(false_free):.1f} %, {100 * max(false_free):.1f} % | "
            f"{statistics.median(speeds):.0f} | {'no: ' + ', '.join(missed) if missed else 'yes'} |"
        )
    lines += [
        "",
        "Targets per world: mean ATE at most half of dead reckoning's, the worst run's "
        f"precision at least {SONAR_TARGET_PRECISION}, the worst run's false free space at most "
        f"{100 * SONAR_TARGET_FALSE_FREE:.0f} %.",
    ]
    return lines


def in_world(start: Pose, trajectory: np.ndarray) -> np.ndarray:
    """Map-frame rows ``t, x, y, theta`` placed at the true start pose: world (x, y)."""
    return np.array([compose(start, Pose(x, y, th))[:2] for _, x, y, th in trajectory])


TARGET_VARIANT = "RBPF, 100 particles"
LOOP_CLOSURE_VARIANT = "RBPF, 100 particles + loop closure"
TARGET_ATE_M = 0.03
TARGET_ATE_SHARE_OF_DEAD_RECKONING = 0.25
TARGET_PRECISION = 0.95


def target_lines(
    ate_per_world: dict[str, dict[str, list[float]]],
    precision_per_world: dict[str, dict[str, list[float]]],
    variant: str = TARGET_VARIANT,
) -> list[str]:
    """The targets per world, on the means: ATE at most 3 cm and at most a quarter
    of dead reckoning's, map precision at least 0.95, for the RBPF with 100 particles."""
    lines = [
        f"Targets per world ({variant}, means over the runs): ATE at most "
        f"{100 * TARGET_ATE_M:.0f} cm and at most a quarter of dead reckoning's; map precision "
        f"at least {TARGET_PRECISION}.",
        "",
        "| world | ATE (cm) | allowed (cm) | ATE met | map precision | precision met |",
        "|---|---:|---:|---|---:|---|",
    ]
    for world_name, rows in ate_per_world.items():
        if variant not in rows:
            continue
        ate = statistics.mean(rows[variant])
        allowed = min(
            TARGET_ATE_M,
            TARGET_ATE_SHARE_OF_DEAD_RECKONING * statistics.mean(rows["dead reckoning"]),
        )
        precision = statistics.mean(precision_per_world[world_name][variant])
        lines.append(
            f"| {world_name} | {100 * ate:.1f} | {100 * allowed:.1f} | "
            f"{'yes' if ate <= allowed else 'no'} | {precision:.3f} | "
            f"{'yes' if precision >= TARGET_PRECISION else 'no'} |"
        )
    return lines


def _fmt(values: list[float] | None, pattern: str, reduce: object) -> str:
    if not values:
        return "—"
    return pattern.format(reduce(values))  # type: ignore[operator]


# -------------------------------------------------------------------- Intel


def intel_observations(limit: int | None) -> tuple[SensorGeometry, list[Observation], np.ndarray]:
    from backend.logs.carmen import read_carmen_reference_poses
    from backend.logs.open_log import open_log

    log = open_log(INTEL_LOG)
    observations = []
    for observation in log.steps:
        observations.append(observation)
        if limit is not None and len(observations) >= limit:
            break
    reference = read_carmen_reference_poses(INTEL_LOG)[: len(observations)]
    if [t for t, _ in reference] != [o.t for o in observations]:
        raise RuntimeError("reference poses do not match the scans one to one")
    return log.header.sensor, observations, np.array([p for _, p in reference], dtype=np.float64)


def ev3_like_cut(
    sensor: SensorGeometry,
    observations: Sequence[Observation],
    stride: int = 10,
    clip_m: float = 2.5,
) -> tuple[SensorGeometry, list[Observation]]:
    """Every ``stride``-th beam, ranges at or beyond ``clip_m`` dropped to "no return"."""
    cut_sensor = replace(
        sensor,
        kind="ev3-like",
        beam_angles_rad=sensor.beam_angles_rad[::stride],
        max_range_m=clip_m,
    )
    cut = []
    for o in observations:
        ranges = np.array(o.ranges_m[::stride], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            ranges[ranges >= clip_m] = np.nan
        cut.append(Observation(o.t, o.odom, ranges, o.truth))
    return cut_sensor, cut


def reference_in_map_frame(reference: np.ndarray) -> np.ndarray:
    """The reference re-expressed relative to its first pose (our map frame convention)."""
    first = Pose(*reference[0])
    return np.array([relative(first, Pose(*p)) for p in reference], dtype=np.float64)


def odometry_as_written(observations: Sequence[Observation], reference: np.ndarray) -> np.ndarray:
    """The corrected log's own ODOM pose at each scan, ``(K, 3)``, in the log's frame.

    That log re-anchors its ODOM stream at every scan's corrected pose (an ODOM line right
    after each FLASER, stamped before it, ``backend.logs.carmen``) and continues it with the
    raw increments, so the pose it holds at scan i is the reference at scan i - 1 moved
    by one scan's odometry. The reader chains the increments instead; this puts the
    re-anchoring back, to show what taking the ODOM poses as written would measure.
    """
    written = [observations[0].odom]
    for i in range(1, len(observations)):
        step = relative(observations[i - 1].odom, observations[i].odom)
        written.append(compose(Pose(*reference[i - 1]), step))
    return np.array(written, dtype=np.float64)


@dataclass(frozen=True)
class OdometryBaseline:
    """The Intel table's raw odometry row, and the ATE of the ODOM poses as written."""

    ate_m: float
    rpe_trans_m: float
    rpe_rot_rad: float
    as_written_ate_m: float


def intel_odometry_baseline(
    observations: Sequence[Observation], reference: np.ndarray
) -> OdometryBaseline:
    """Dead reckoning (the chained odometry) against the reference poses, both taken
    relative to their first pose; SE(2)-aligned ATE and consecutive-scan RPE."""
    ref = reference_in_map_frame(reference)
    est = dead_reckoning(observations).trajectory[:, 1:]
    trans, rot = rpe(est, ref)
    written = reference_in_map_frame(odometry_as_written(observations, reference))
    return OdometryBaseline(
        ate_m(est[:, :2], ref[:, :2]), trans, rot, ate_m(written[:, :2], ref[:, :2])
    )


def intel_section(quick: bool) -> list[str]:
    if not INTEL_LOG.exists():
        return ["### Intel Research Lab", "", f"(skipped: {INTEL_LOG} not found)"]
    limit = 150 if quick else None
    sensor, observations, reference = intel_observations(limit)
    ref = reference_in_map_frame(reference)
    laser = SlamSettings.for_sensor(sensor)
    cut_sensor, cut = ev3_like_cut(sensor, observations)
    cases: list[tuple[str, SensorGeometry, list[Observation], dict[str, object]]] = [
        (
            "single map, 30 particles, 180 beams",
            sensor,
            observations,
            {"mode": "single", "particles": 30},
        ),
        ("RBPF, 30 particles, 180 beams", sensor, observations, {"particles": 30}),
    ]
    if not quick:
        cases.append(("RBPF, 100 particles, 180 beams", sensor, observations, {"particles": 100}))
    cases += [
        (
            "single map, 30 particles, EV3-like cut",
            cut_sensor,
            cut,
            {"mode": "single", "particles": 30},
        ),
        ("RBPF, 30 particles, EV3-like cut", cut_sensor, cut, {"particles": 30}),
    ]
    if not quick:  # which half of the cut loses the filter: the range, or the beams
        for name, stride, clip_m in (
            ("RBPF, 30 particles, 180 beams clipped to 2.5 m", 1, 2.5),
            ("RBPF, 30 particles, every 10th beam at full range", 10, 50.0),
        ):
            part_sensor, part = ev3_like_cut(sensor, observations, stride, clip_m)
            cases.append((name, part_sensor, part, {"particles": 30}))
    odometry = intel_odometry_baseline(observations, reference)
    duration_s = observations[-1].t - observations[0].t
    lines = [
        f"### Intel Research Lab (CARMEN, {len(observations)} scans over {duration_s:.0f} s of log, "
        f"{laser.resolution_m * 100:.0f} cm cells); reference = the corrected log's FLASER poses",
        "",
        "EV3-like cut: every 10th beam (18 over 180°), ranges clipped to 2.5 m. A scan is "
        f"filtered after {laser.min_travel_m:g} m or {laser.min_turn_rad:g} rad of travel (the "
        "laser defaults), the others placed by odometry; scans/s count every scan.",
        "",
        "| variant | ATE (m) | RPE consecutive, trans (cm) | RPE rot (deg) | scans/s | map memory per particle (KiB) |",
        "|---|---|---|---|---|---|",
        f"| raw odometry | {odometry.ate_m:.3f} | {100 * odometry.rpe_trans_m:.1f} | "
        f"{math.degrees(odometry.rpe_rot_rad):.2f} | — | — |",
    ]
    for name, case_sensor, case_obs, overrides in cases:
        settings = replace(laser, **overrides)  # type: ignore[arg-type]
        if case_sensor is not sensor:
            settings = replace(settings, free_range_m=None)
        result = run_engine(case_sensor, settings, case_obs)
        est = result.trajectory[:, 1:]
        trans, rot = rpe(est, ref)
        lines.append(
            f"| {name} | {ate_m(est[:, :2], ref[:, :2]):.3f} | {100 * trans:.1f} | "
            f"{math.degrees(rot):.2f} | {result.scans_per_second:.0f} | "
            f"{result.memory_per_particle_bytes / 1024:.1f} |"
        )
    lines += ["", *odometry_note(odometry)]
    if not quick:
        lines += [
            "",
            "Why the EV3-like cut is lost (issue 15 asked for 0.5 m): each half of the cut is "
            "enough to lose the filter (the two rows above). Intel's odometry drifts by metres "
            "(the raw odometry row); clipped at 2.5 m, or thinned to 18 beams, the scans no "
            "longer hold the filter's heading against it. With the full scan it stays within "
            "centimetres.",
        ]
    return lines


def odometry_note(odometry: OdometryBaseline) -> list[str]:
    """What the raw odometry row is, and why the log's ODOM poses as written are not it."""
    return [
        "Raw odometry is dead reckoning: the ODOM increments between consecutive scans (ODOM "
        "interpolated at each FLASER time), chained from the first scan and SE(2)-aligned to "
        "the FLASER poses. This corrected log re-anchors its ODOM stream at every scan's "
        "corrected pose (an ODOM line right after each FLASER, stamped before it), so its ODOM "
        "poses taken as written are the reference plus one scan's odometry and score an ATE of "
        f"{odometry.as_written_ate_m:.3f} m, which measures one scan's odometry error, not "
        "dead reckoning."
    ]


def breezy_section() -> list[str]:
    """BreezySLAM's exp1.dat (682 beams, wheel ticks, no ground truth): speed only."""
    from backend.logs.open_log import open_log

    if not BREEZY_LOG.exists():
        return []
    log = open_log(BREEZY_LOG)
    observations = list(log.steps)
    # The laser defaults: exp1's 10 Hz scans, 6 cm apart, are filtered only after the update
    # thresholds' travel or turn, the rest placed by odometry (docs/slam_tuning.md).
    settings = SlamSettings.for_sensor(log.header.sensor)
    result = run_engine(log.header.sensor, settings, observations)
    assert result.engine is not None
    grid = result.engine.best_map()
    EXP1_PICTURE.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(EXP1_PICTURE, map_png_bytes(grid))
    processed = result.engine.processed_count
    return [
        f"### BreezySLAM exp1.dat ({len(observations)} scans of {log.header.sensor.beam_count} beams)",
        "",
        f"RBPF, {settings.particles} particles: {result.scans_per_second:.0f} scans/s "
        f"({processed} scans processed by the filter after {settings.min_travel_m:.2f} m or "
        f"{settings.min_turn_rad:.2f} rad of travel, the others placed by odometry; "
        f"map memory per particle {result.memory_per_particle_bytes / 1024:.1f} KiB). "
        "No ground truth; the map (1 pixel = "
        f"{grid.resolution_m * 100:.0f} cm, white free, black walls, grey unknown):",
        "",
        f"![BreezySLAM exp1.dat, RBPF with 30 particles]({EXP1_PICTURE.relative_to(REPO_ROOT)})",
    ]


def run(quick: bool = False) -> str:
    """The ``## SLAM engine`` section of BENCHMARKS.md."""
    started = time.perf_counter()
    paragraphs = (__doc__ or "").split("\n\n")[1:]
    about = "\n\n".join(p.strip() for p in paragraphs if not p.startswith("``run("))
    lines = ["## SLAM engine", "", about, ""]
    lines += [*sim_section(quick), ""]
    lines += [*sonar_section(quick), ""]
    lines += [*kernel_warmup.lines(), ""]
    lines += [*intel_section(quick), ""]
    if not quick:
        lines += [*breezy_section(), ""]
    lines.append(
        f"(this section took {time.perf_counter() - started:.0f} s{', quick mode' if quick else ''})"
    )
    return "\n".join(lines) + "\n"
