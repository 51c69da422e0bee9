"""``python -m backend``: serve the dashboard, record simulated runs, run SLAM offline, benchmark."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from backend.cli import bench, record, serve, slam

COMMANDS = {
    "serve": (serve, "serve the dashboard and its API"),
    "record": (record, "drive the simulated EV3 with a policy and write a JSON Lines log"),
    "slam": (slam, "run SLAM offline on a recorded log and write the map and trajectory"),
    "bench": (bench, "measure speed and accuracy and write BENCHMARKS.md"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m backend", description=__doc__)
    subcommands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, summary) in COMMANDS.items():
        sub = subcommands.add_parser(name, help=summary, description=module.__doc__)
        module.add_arguments(sub)
        sub.set_defaults(run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
