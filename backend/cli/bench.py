"""Run the benchmarks and write their results, with the machine they ran on, to a Markdown file.

Speed is measured here and never asserted in tests: machines are shared and
noisy, so each benchmark reports medians over repeats and ratios within one run.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import os
import platform
import re
import sys
import time
from pathlib import Path

import numpy as np

SUITES = {
    "sim": "backend.bench.sim_speed",
    "slam": "backend.bench.slam_accuracy",
    "engine": "backend.bench.engine_speed",
    "explore": "backend.bench.exploration",
    "service": "backend.bench.service_load",
    "growth": "backend.bench.service_growth",
    "dashboard": "backend.bench.dashboard_fps",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, default=Path("BENCHMARKS.md"), help="Markdown file to write"
    )
    parser.add_argument(
        "--only", choices=sorted(SUITES), action="append", help="run only this suite (repeatable)"
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats, for a smoke run")
    parser.add_argument(
        "--update",
        action="store_true",
        help="with --only: replace just those suites' sections in an existing --out file, "
        "keeping the others (each section says what it measured)",
    )


def run(args: argparse.Namespace) -> int:
    names = args.only or list(SUITES)
    sections = []
    for name in names:
        print(f"benchmark {name} ...", file=sys.stderr, flush=True)
        started = time.perf_counter()
        module = importlib.import_module(SUITES[name])
        sections.append(module.run(quick=args.quick).rstrip() + "\n")
        print(f"benchmark {name} done in {time.perf_counter() - started:.0f} s", file=sys.stderr)
    if args.update and args.out.exists():
        text = merge_sections(args.out.read_text(encoding="utf-8"), sections, _updated_line(names))
    else:
        text = _preamble(args) + "\n" + "\n".join(sections)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def merge_sections(existing: str, sections: list[str], note: str) -> str:
    """``existing`` with each of ``sections`` in place of the one with the same ``## ``
    heading (new ones at the end), and ``note`` added after the preamble's first paragraph."""
    head, *old = re.split(r"(?m)^(?=## )", existing)
    by_heading = {section.splitlines()[0]: section for section in sections}
    merged = [by_heading.pop(part.splitlines()[0], part) for part in old]
    merged += by_heading.values()
    paragraphs = head.rstrip("\n").split("\n\n")
    paragraphs.insert(2, note)
    body = "".join(part.rstrip("\n") + "\n\n" for part in merged)
    return "\n\n".join(paragraphs) + "\n\n" + body.rstrip("\n") + "\n"


def _updated_line(names: list[str]) -> str:
    return (
        f"Updated by `python -m backend bench --update --only {' --only '.join(names)}` on "
        f"{datetime.date.today().isoformat()} ({_cpu_name()}, {os.cpu_count()} cores): those "
        "sections are from that run, the others from the run above."
    )


def _preamble(args: argparse.Namespace) -> str:
    command = "make bench" if not args.quick else "python -m backend bench --quick"
    return (
        "# Benchmarks\n\n"
        f"Written by `{command}` on {datetime.date.today().isoformat()}: "
        f"{_cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}. Figures are medians over repeats within this one run; "
        "compare ratios, not absolute numbers, across machines.\n"
    )


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"
