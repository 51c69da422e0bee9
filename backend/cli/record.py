"""Drive the simulated EV3 through a world with a policy and write the run as a JSON Lines log.

A policy that plans on the map (explore) gets a SLAM engine in the loop; the log is the
same either way (odometry and scans), for ``slam`` to map offline.

Example: python -m backend record --world sim_worlds/labyrinth.yaml --policy wall-follow
         --steps 200 --seed 1 --out run.jsonl
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from backend.explore.policy import run_policy
from backend.explore.registry import POLICY_NAMES, make_policy
from backend.links.sim_link import open_sim_link
from backend.logs.base import LogHeader
from backend.logs.jsonl import LogWriter
from backend.sim.sensors import SENSOR_KINDS
from backend.sim.world import WorldError, load_world
from backend.slam.engine import SlamEngine
from backend.slam.settings import SlamSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--world", type=Path, required=True, help="world YAML, e.g. sim_worlds/arena.yaml"
    )
    parser.add_argument("--policy", choices=POLICY_NAMES, default="wall-follow")
    parser.add_argument(
        "--steps", type=int, default=200, help="number of scans to record (default 200)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed for every random draw (default 0)"
    )
    parser.add_argument(
        "--sensor", choices=sorted(SENSOR_KINDS), default="ir", help="range sensor (default: ir)"
    )
    parser.add_argument(
        "--particles",
        type=int,
        default=None,
        help="explore only: particles of the SLAM engine it plans on (default: the sensor's)",
    )
    parser.add_argument(
        "--keys",
        default="",
        help="teleop only: the keys to play, one step each, e.g. wwwwaaddss (W/A/S/D)",
    )
    parser.add_argument("--out", type=Path, required=True, help="log file to write (.jsonl)")


def run(args: argparse.Namespace) -> int:
    if args.steps < 1:
        print("error: --steps must be at least 1", file=sys.stderr)
        return 2
    if args.particles is not None and args.particles < 1:
        print("error: --particles must be at least 1", file=sys.stderr)
        return 2
    try:
        world = load_world(args.world)
    except (OSError, WorldError) as error:
        print(f"error: cannot load the world {args.world}: {error}", file=sys.stderr)
        return 2
    link = open_sim_link(world, sensor_kind=args.sensor, seed=args.seed)
    try:
        policy = make_policy(
            args.policy, link.sensor, link.robot, teleop_commands=args.keys, finish_when_idle=True
        )
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    engine: SlamEngine | None = None
    if policy.needs_map:  # it plans on the SLAM estimate: run the engine on every scan
        particles = {} if args.particles is None else {"particles": args.particles}
        settings = SlamSettings.for_sensor(link.sensor, seed=args.seed, **particles)
        engine = SlamEngine(link.sensor, settings, start_pose=world.start)  # the world frame
    header = LogHeader(
        sensor=link.sensor,
        robot=link.robot,
        meta={
            "source": "sim",
            "world": world.name,
            "policy": args.policy,
            "seed": args.seed,
            "start": list(world.start),  # SLAM on this log then maps in the world frame
        },
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", encoding="utf-8") as stream:
        writer = LogWriter(stream, header)
        steps = run_policy(link, policy, args.steps, on_observation=writer.write, engine=engine)
    ended = "the policy was done" if steps < args.steps else "the step limit"
    print(
        f"wrote {steps} steps to {args.out} ({ended}; {link.bumps} moves ended at a wall)",
        file=sys.stderr,
    )
    return 0
