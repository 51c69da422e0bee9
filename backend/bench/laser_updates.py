"""Update thresholds for laser logs: scans/s, Intel ATE and map figures over a small grid.

GMapping filters a scan only after ``linearUpdate`` (1.0 m) of travel or
``angularUpdate`` (0.5 rad) of turning, slam_toolbox after
``minimum_travel_distance`` (0.5 m) or ``minimum_travel_heading`` (0.5 rad); the
scans in between are placed by odometry. This measures the engine's
``min_travel_m`` / ``min_turn_rad`` over a grid of such pairs on BreezySLAM's
exp1 and exp2 and on the Intel Research Lab log, at 30 particles (the laser
default) with the filter seeds ``SEEDS``, and on a few pairs at 100 with the
first three; every figure is the median over the seeds:

* scans/s counting every scan of the log (``engine.update`` on each, skipped
  ones included), by the wall clock and per CPU second of the process (steadier
  on a shared machine);
* ATE (m) against Intel's corrected poses (``slam_accuracy``'s code);
* two map figures, for logs without ground truth: *wall thickness*, the mean
  over occupied cells of the occupied cells in the 5 x 5 square around each,
  divided by 5 (1.0 for straight single walls one cell thick, 2.0 for walls two
  cells thick or doubled within two cells); and *agreement* with the map made
  from every scan at 100 particles (the slowest setting): the share of the
  map's occupied cells within ``AGREEMENT_RADIUS_M`` of one of its walls, and
  the share of its walls within that of the map's (precision and recall), the
  maps placed by the SE(2) alignment of their trajectories. A run whose precision
  is below ``BENT_PRECISION`` counts as a bent map (walls bent or drawn twice).

``python -m backend.bench.laser_updates [--quick] [--out FILE]`` prints a
Markdown table (docs/slam_tuning.md, "Laser update thresholds").
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from backend.bench.slam_accuracy import (
    align_se2,
    ate_m,
    intel_observations,
    reference_in_map_frame,
    run_engine,
)
from backend.logs.datasets import BREEZY_EXP1, BREEZY_EXP2, INTEL_LOG, datasets_dir
from backend.slam.geometry import SensorGeometry
from backend.slam.grid_map import OccupancyGrid
from backend.slam.observation import Observation
from backend.slam.settings import SlamSettings

# (min_travel_m, min_turn_rad); (0, 0) is every scan and the agreement's reference.
THRESHOLDS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (0.3, 0.25),
    (0.5, 0.15),
    (0.5, 0.5),  # slam_toolbox's defaults
    (0.75, 0.15),
    (1.0, 0.1),
    (1.0, 0.15),
    (1.0, 0.2),
    (1.0, 0.5),  # GMapping's defaults
    (2.0, 1.0),
)
THRESHOLDS_100 = ((0.0, 0.0), (0.5, 0.5), (1.0, 0.15))  # at 100 particles, SEEDS_100
QUICK_THRESHOLDS = ((0.0, 0.0), (0.5, 0.5))
SEEDS = (0, 1, 2, 3, 4, 5)  # filter seeds: every figure is the median over them (0: the CLI's)
SEEDS_100 = SEEDS[:3]  # fewer at 100 particles, three times as slow
BENT_PRECISION = 0.8  # a map agreeing less than this with the every-scan map is bent or doubled
REFERENCE_PARTICLES = 100
AGREEMENT_RADIUS_M = 0.10  # two 5 cm cells
THICKNESS_WINDOW = 5  # cells


# ------------------------------------------------------------------ map figures


def wall_thickness(grid: OccupancyGrid) -> float:
    """Mean occupied cells in the 5 x 5 square around an occupied cell, over 5: 1.0 for a
    straight wall one cell thick, 2.0 for one two cells thick or doubled a cell apart."""
    occupied = grid.classes() == 1
    if not occupied.any():
        return float("nan")
    share = ndimage.uniform_filter(occupied.astype(np.float64), THICKNESS_WINDOW, mode="constant")
    return float(share[occupied].mean() * THICKNESS_WINDOW)


def _distance_to_walls_m(grid: OccupancyGrid, points_m: np.ndarray) -> np.ndarray:
    """Distance (m) from each map-frame point to the nearest occupied cell of ``grid``
    (infinite outside it)."""
    occupied = grid.classes() == 1
    distance = ndimage.distance_transform_edt(~occupied) * grid.resolution_m
    rows_n = grid.shape[0]
    cols = np.floor((points_m[:, 0] - grid.origin_xy_m[0]) / grid.resolution_m).astype(int)
    rows = rows_n - 1 - np.floor((points_m[:, 1] - grid.origin_xy_m[1]) / grid.resolution_m)
    rows = rows.astype(int)
    inside = (rows >= 0) & (rows < rows_n) & (cols >= 0) & (cols < grid.shape[1])
    out = np.full(len(points_m), np.inf)
    out[inside] = distance[rows[inside], cols[inside]]
    return out


def agreement(
    grid: OccupancyGrid,
    trajectory: np.ndarray,
    reference: OccupancyGrid,
    ref_trajectory: np.ndarray,
) -> tuple[float, float]:
    """(precision, recall) of ``grid``'s walls against ``reference``'s, within
    AGREEMENT_RADIUS_M, after aligning the trajectories (rows ``t, x, y, theta``)."""
    rotation, shift = align_se2(trajectory[:, 1:3], ref_trajectory[:, 1:3])
    ours = grid.occupied_points_m()
    theirs = reference.occupied_points_m()
    if len(ours) == 0 or len(theirs) == 0:
        return float("nan"), float("nan")
    precision = _distance_to_walls_m(reference, ours @ rotation.T + shift) <= AGREEMENT_RADIUS_M
    back = (theirs - shift) @ rotation  # R^T (p - t), row-wise
    recall = _distance_to_walls_m(grid, back) <= AGREEMENT_RADIUS_M
    return float(precision.mean()), float(recall.mean())


# ------------------------------------------------------------------------ runs


@dataclass
class Row:
    """One setting on one log, each figure the median over the filter seeds."""

    log: str
    particles: int
    travel_m: float
    turn_rad: float
    processed: int
    scans: int
    scans_per_second: float  # wall clock, engine.update on every scan of the log
    cpu_scans_per_second: float  # per CPU second of the process, best_trajectory included
    ate_m: float | None
    worst_ate_m: float | None
    thickness: float
    precision: float
    worst_precision: float
    bent: int  # runs whose precision is below BENT_PRECISION
    runs: int
    recall: float


@dataclass
class LaserLog:
    name: str
    sensor: SensorGeometry
    observations: list[Observation]
    reference_xy: np.ndarray | None  # Intel's corrected poses in the map frame


def load_logs(quick: bool) -> list[LaserLog]:
    from backend.logs.open_log import open_log

    logs = []
    for name in (BREEZY_EXP1, BREEZY_EXP2):
        path = datasets_dir() / name
        if path.exists():
            log = open_log(path)
            observations = list(log.steps)
            if quick:
                observations = observations[:150]
            logs.append(LaserLog(name, log.header.sensor, observations, None))
    if (datasets_dir() / INTEL_LOG).exists():
        sensor, observations, reference = intel_observations(150 if quick else None)
        ref = reference_in_map_frame(reference)[:, :2]
        logs.append(LaserLog(INTEL_LOG, sensor, observations, ref))
    return logs


def measure_log(
    log: LaserLog,
    cases: Sequence[tuple[int, float, float]],
    seeds: Sequence[int],
    pictures: Path | None = None,
) -> list[Row]:
    """Each ``(particles, min_travel_m, min_turn_rad)`` on one log, once per filter seed.
    The agreement's reference is every scan at REFERENCE_PARTICLES with the first seed."""
    base = SlamSettings.for_sensor(log.sensor)
    ref_settings = replace(
        base, particles=REFERENCE_PARTICLES, min_travel_m=0.0, min_turn_rad=0.0, seed=seeds[0]
    )
    ref_run = run_engine(log.sensor, ref_settings, log.observations)
    assert ref_run.engine is not None
    reference = (ref_run.engine.best_map(), ref_run.trajectory)
    rows = []
    for count, travel, turn in cases:
        runs = []
        for seed in seeds if count != 100 else seeds[: len(SEEDS_100)]:
            settings = replace(
                base, particles=count, min_travel_m=travel, min_turn_rad=turn, seed=seed
            )
            cpu = time.process_time()
            result = run_engine(log.sensor, settings, log.observations)
            cpu_sps = len(log.observations) / (time.process_time() - cpu)
            assert result.engine is not None
            grid = result.engine.best_map()
            if pictures is not None and seed == seeds[0]:
                from backend.export.map_files import map_png_bytes

                pictures.mkdir(parents=True, exist_ok=True)
                stem = f"{log.name.split('.')[0]}-p{count}-{travel:g}m-{turn:g}rad.png"
                (pictures / stem).write_bytes(map_png_bytes(grid))
            ate = None
            if log.reference_xy is not None:
                ate = ate_m(result.trajectory[:, 1:3], log.reference_xy)
            precision, recall = agreement(grid, result.trajectory, *reference)
            runs.append(
                (
                    result.engine.processed_count,
                    result.scans_per_second,
                    cpu_sps,
                    ate,
                    wall_thickness(grid),
                    precision,
                    recall,
                )
            )
        ates = [r[3] for r in runs if r[3] is not None]
        row = Row(
            log=log.name,
            particles=count,
            travel_m=travel,
            turn_rad=turn,
            processed=round(statistics.median(r[0] for r in runs)),
            scans=len(log.observations),
            scans_per_second=statistics.median(r[1] for r in runs),
            cpu_scans_per_second=statistics.median(r[2] for r in runs),
            ate_m=statistics.median(ates) if ates else None,
            worst_ate_m=max(ates) if ates else None,
            thickness=statistics.median(r[4] for r in runs),
            precision=statistics.median(r[5] for r in runs),
            worst_precision=min(r[5] for r in runs),
            bent=sum(1 for r in runs if r[5] < BENT_PRECISION),
            runs=len(runs),
            recall=statistics.median(r[6] for r in runs),
        )
        print(_line(row), file=sys.stderr, flush=True)
        rows.append(row)
    return rows


def _line(row: Row) -> str:
    ate = "—"
    if row.ate_m is not None and row.worst_ate_m is not None:
        ate = f"{row.ate_m:.3f} ({row.worst_ate_m:.3f})"
    every = row.travel_m == 0.0 and row.turn_rad == 0.0
    pair = "every scan" if every else f"{row.travel_m:g} m / {row.turn_rad:g} rad"
    return (
        f"| {row.log} | {row.particles} | {pair} | {row.processed} of {row.scans} | "
        f"{row.scans_per_second:.0f} | {row.cpu_scans_per_second:.0f} | {ate} | "
        f"{row.thickness:.2f} | {row.precision:.3f} ({row.worst_precision:.3f}) | "
        f"{row.bent} of {row.runs} | {row.recall:.3f} |"
    )


def table(rows: Sequence[Row]) -> list[str]:
    ordered = sorted(rows, key=lambda r: (r.log, r.particles, r.travel_m, r.turn_rad))
    return [
        "| log | particles | update after | scans filtered | scans/s (all scans) | "
        "per CPU second | ATE (m), median (worst) | wall thickness | "
        "precision vs every scan, median (worst) | bent maps | recall vs every scan |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        *(_line(r) for r in ordered),
    ]


def cases_for(quick: bool) -> list[tuple[int, float, float]]:
    if quick:
        return [(30, t, r) for t, r in QUICK_THRESHOLDS]
    cases = [(30, t, r) for t, r in THRESHOLDS]
    return cases + [(100, t, r) for t, r in THRESHOLDS_100]


def run(quick: bool = False, seeds: Sequence[int] = SEEDS, pictures: Path | None = None) -> str:
    started = time.perf_counter()
    rows: list[Row] = []
    for log in load_logs(quick):
        rows += measure_log(log, cases_for(quick), seeds[:1] if quick else seeds, pictures)
    minutes = (time.perf_counter() - started) / 60.0
    return "\n".join([*table(rows), "", f"(took {math.ceil(minutes)} min)"]) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="150 scans, two settings")
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=list(SEEDS), help="filter seeds per setting"
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the table here")
    parser.add_argument("--pictures", type=Path, default=None, help="write each map as PNG")
    args = parser.parse_args(argv)
    text = run(args.quick, args.seeds, args.pictures)
    print(text)
    if args.out is not None:
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
