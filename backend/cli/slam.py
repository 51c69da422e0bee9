"""Run SLAM offline on a recorded log and write the map, the trajectory and run statistics.

Example: python -m backend slam run.jsonl --out out/ --particles 30 --seed 1
         python -m backend slam ../shared/datasets/intel-corrected.log.gz --out intel/

Reads our JSON Lines logs, CARMEN logs (.log/.clf, also gzip-compressed) and
BreezySLAM .dat logs (the format is sniffed from the content). Writes into
--out: map.pgm + map.yaml (ROS map_server, trinary), map.png, map.npy,
map_quadtree.pickle, trajectory.csv (t,x,y,theta; one row per scan, t as in
the log) and stats.json. A simulator log whose header has the start pose is
mapped in the world frame (the map lies on the world image); any other log
from its first pose at (0, 0, 0). A malformed log line stops the run with its
line number and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path
from typing import Any

from backend.export.map_files import export_all
from backend.files import write_atomic
from backend.logs.base import LogFormatError
from backend.logs.open_log import open_log
from backend.slam.engine import ORIGIN, SlamEngine
from backend.slam.loop_closure import LoopClosureSettings
from backend.slam.settings import MODES, UPDATE_THRESHOLDS, SlamSettings

PROGRESS_INTERVAL_S = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log", type=Path, help="log file (.jsonl, CARMEN .log/.clf[.gz], BreezySLAM .dat)"
    )
    parser.add_argument("--out", type=Path, required=True, help="directory for the output files")
    parser.add_argument(
        "--particles",
        type=int,
        default=None,
        help="number of particles (default: 100 for IR/ultrasonic, 30 for laser logs)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--mode", choices=MODES, default="rbpf", help="rbpf (default) or single map"
    )
    parser.add_argument(
        "--resolution",
        type=float,
        default=None,
        help="map cell size in metres (default: 0.01 for IR/ultrasonic, 0.05 for laser logs)",
    )
    parser.add_argument(
        "--max-scans", type=int, default=None, help="process only the first N scans"
    )
    ev3, laser = UPDATE_THRESHOLDS["ev3"], UPDATE_THRESHOLDS["laser"]
    parser.add_argument(
        "--linear-update",
        type=float,
        default=None,
        metavar="M",
        help="filter and map a scan only after this much travel in metres, as GMapping's "
        f"linearUpdate (default: {ev3.travel_m:g} for IR/ultrasonic, {laser.travel_m:g} for "
        "laser logs; the other scans are placed by odometry; 0 is no travel threshold, and "
        "--linear-update 0 --angular-update 0 filters every scan)",
    )
    parser.add_argument(
        "--loop-closure",
        action="store_true",
        help="after the filter, close the loops it missed (a pose graph over its path with "
        "submap matching) before writing the map and trajectory",
    )
    parser.add_argument(
        "--walls",
        choices=("square", "any"),
        default=None,
        help="square: the walls meet at right angles, so every straight wall in a scan fixes "
        "the heading modulo 90 degrees (default for IR/ultrasonic); any: no assumption "
        "(default for laser logs; use it for a maze with slanted or curved walls)",
    )
    parser.add_argument(
        "--angular-update",
        type=float,
        default=None,
        metavar="RAD",
        help="... or after this much turning in radians, as GMapping's angularUpdate "
        f"(default: {ev3.turn_rad:g} for IR/ultrasonic, {laser.turn_rad:g} for laser logs)",
    )


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    if args.particles is not None and args.particles < 1:
        print("error: --particles must be at least 1", file=sys.stderr)
        return 2
    try:
        log = open_log(args.log)
    except (LogFormatError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    overrides: dict[str, Any] = {"mode": args.mode, "seed": args.seed}
    if args.particles is not None:
        overrides["particles"] = args.particles
    if args.resolution is not None:
        overrides["resolution_m"] = args.resolution
    if args.linear_update is not None:
        overrides["min_travel_m"] = args.linear_update
    if args.angular_update is not None:
        overrides["min_turn_rad"] = args.angular_update
    if args.loop_closure:
        overrides["loop_closure"] = LoopClosureSettings()
    if args.walls is not None:
        overrides["rectilinear_walls"] = args.walls == "square"
    try:
        settings = SlamSettings.for_sensor(log.header.sensor, **overrides)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    # A simulator log recorded in a world maps in the world frame; any other from (0, 0, 0).
    start = log.header.start_pose
    engine = SlamEngine(log.header.sensor, settings, start if start is not None else ORIGIN)
    progress = _Progress(enabled=sys.stderr.isatty())
    scans = 0
    slam_seconds = 0.0
    try:
        for observation in log.steps:
            if args.max_scans is not None and scans >= args.max_scans:
                break
            tick = time.perf_counter()
            engine.update(observation)
            slam_seconds += time.perf_counter() - tick
            scans += 1
            progress.show(scans, slam_seconds)
    except LogFormatError as error:
        progress.done()
        print(f"error: {error}", file=sys.stderr)
        return 2
    progress.done()
    if scans == 0:
        print(f"error: {args.log} contains no scans", file=sys.stderr)
        return 2
    tick = time.perf_counter()
    grid = engine.best_map()
    map_seconds = time.perf_counter() - tick
    export_all(grid, args.out)
    stats = {
        "log": str(args.log),
        "source": log.header.meta.get("source"),
        "sensor": log.header.sensor.kind,
        "beams": log.header.sensor.beam_count,
        "scans": scans,
        "filtered_scans": engine.processed_count,  # the others placed by odometry (--linear-update)
        "linear_update_m": settings.min_travel_m,
        "angular_update_rad": settings.min_turn_rad,
        "particles": settings.particles,
        "mode": settings.mode,
        "seed": settings.seed,
        "resolution_m": settings.resolution_m,
        "start_pose": list(engine.start_pose),  # the first pose, in the map frame
        "wall_seconds": round(time.perf_counter() - started, 3),
        "slam_seconds": round(slam_seconds, 3),
        "map_seconds": round(map_seconds, 3),  # the final map, loop closure included
        "loop_closure": settings.loop_closure is not None,
        "loops_closed": engine.loops_closed,
        "rectilinear_walls": settings.rectilinear_walls,
        "right_angle_confidence": engine.right_angle_confidence,
        "scans_per_second": round(scans / slam_seconds, 1) if slam_seconds > 0 else None,
        "peak_memory_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "map_memory_per_particle_bytes": round(engine.memory_bytes_per_particle()),
        "map_cells": list(grid.shape),
    }
    write_atomic(args.out / "stats.json", (json.dumps(stats, indent=2) + "\n").encode("utf-8"))
    print(
        f"{scans} scans ({engine.processed_count} filtered, the others placed by odometry) "
        f"at {stats['scans_per_second']} scans/s; wrote {args.out}/",
        file=sys.stderr,
    )
    return 0


class _Progress:
    """A single updating line on a terminal; silent when stderr is a file or pipe."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._last = 0.0

    def show(self, scans: int, seconds: float) -> None:
        now = time.perf_counter()
        if not self.enabled or now - self._last < PROGRESS_INTERVAL_S:
            return
        self._last = now
        rate = scans / seconds if seconds > 0 else 0.0
        print(f"\r{scans} scans, {rate:.0f} scans/s", end="", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.enabled and self._last:
            print(file=sys.stderr)
