"""Load on the live service: 8 simulated sessions with 3 WebSocket viewers each.

The server runs as a real subprocess (``python -m backend serve`` on 127.0.0.1),
so its CPU time and peak memory are its own; the viewers are asyncio WebSocket
clients in this process that decode every frame. Sessions run as fast as
possible (speed 0) with the wall-following policy, so the machine is saturated
and the figures show what a viewer gets under full load: frames per second
(the server sends at most 30), the 95th percentile of the interval between
frames, and bytes per update frame after the snapshot.
"""

from __future__ import annotations

import asyncio
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from backend.bench.server_process import Server, request
from backend.service.frames import decode_frame

SESSIONS = 8
VIEWERS_PER_SESSION = 3
SHUTDOWN_LIMIT_S = 120.0  # a graceful stop that takes longer is cut short (and reported)
WORLDS = ("labyrinth", "office", "loops", "arena")
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


@dataclass
class ViewerStats:
    frames: int = 0
    errors: int = 0
    snapshot_bytes: int = 0
    update_bytes: list[int] = field(default_factory=list)
    arrivals: list[float] = field(default_factory=list)


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section ``## Service load``."""
    duration_s = 10.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as folder:
        result = _measure(Path(folder), duration_s)
    return _report(result, duration_s)


def _measure(folder: Path, duration_s: float) -> dict[str, Any]:
    server = Server(folder)
    base = server.base
    try:
        ids = [
            request(
                f"{base}/api/sessions",
                {
                    "world_id": WORLDS[i % len(WORLDS)],
                    "policy": "wall-follow",
                    "particles": 100,
                    "seed": i,
                    "max_steps": 100_000,
                    "speed": 0,
                },
            )["id"]
            for i in range(SESSIONS)
        ]
        cpu_before = _cpu_seconds(server.pid)
        viewers = asyncio.run(_watch(server.port, ids, duration_s))
        cpu_s = _cpu_seconds(server.pid) - cpu_before
        peak_rss_mb = _peak_rss_mb(server.pid)
        sessions = [request(f"{base}/api/sessions/{i}") for i in ids]
    finally:
        # A graceful stop: every session pauses and writes its final snapshot.
        shutdown_s = server.stop(SHUTDOWN_LIMIT_S)
    return {
        "viewers": viewers,
        "cpu_s": cpu_s,
        "peak_rss_mb": peak_rss_mb,
        "sessions": sessions,
        "shutdown_s": shutdown_s,
    }


async def _watch(port: int, ids: list[str], duration_s: float) -> list[ViewerStats]:
    from websockets.asyncio.client import connect

    stats = [ViewerStats() for _ in range(len(ids) * VIEWERS_PER_SESSION)]

    async def viewer(session_id: str, record: ViewerStats, starter: bool) -> None:
        async with connect(f"ws://127.0.0.1:{port}/ws/sessions/{session_id}", max_size=None) as ws:
            if starter:
                await ws.send(json.dumps({"type": "control", "action": "start"}))
            end = time.monotonic() + duration_s
            while (left := end - time.monotonic()) > 0:
                try:
                    data = await asyncio.wait_for(ws.recv(), timeout=left)
                except TimeoutError:
                    break
                assert isinstance(data, bytes)
                frame = decode_frame(data)
                record.arrivals.append(time.monotonic())
                record.frames += 1
                if frame.type == "error":
                    record.errors += 1
                elif frame.type == "snapshot":
                    record.snapshot_bytes = len(data)
                else:
                    record.update_bytes.append(len(data))

    tasks = []
    for index, session_id in enumerate(ids):
        for k in range(VIEWERS_PER_SESSION):
            record = stats[index * VIEWERS_PER_SESSION + k]
            tasks.append(viewer(session_id, record, starter=k == 0))
    results = await asyncio.gather(*tasks, return_exceptions=True)
    for record, outcome in zip(stats, results, strict=True):
        if isinstance(outcome, BaseException):
            record.errors += 1
    return stats


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime + stime


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _report(result: dict[str, Any], duration_s: float) -> str:
    viewers: list[ViewerStats] = result["viewers"]
    fps = [v.frames / duration_s for v in viewers]
    intervals = [b - a for v in viewers for a, b in zip(v.arrivals, v.arrivals[1:], strict=False)]
    p95_ms = (
        1000 * statistics.quantiles(intervals, n=20)[-1] if len(intervals) >= 20 else float("nan")
    )
    update_bytes = [b for v in viewers for b in v.update_bytes]
    errors = sum(v.errors for v in viewers)
    steps = [s["steps"] for s in result["sessions"]]
    scans = [s["stats"].get("scans_per_s") or 0.0 for s in result["sessions"]]
    lines = [
        "## Service load",
        "",
        f"{SESSIONS} simulated sessions (wall-follow, 100 particles, speed 0: as fast as possible, "
        f"worlds {', '.join(WORLDS)}), {VIEWERS_PER_SESSION} WebSocket viewers each, "
        f"{duration_s:.0f} s; the server is a separate process, the viewers decode every frame.",
        "",
        "| figure | value |",
        "|---|---|",
        f"| errors (error frames or failed connections) | {errors} |",
        f"| frames per second per viewer (median, min) | {statistics.median(fps):.1f}, {min(fps):.1f} |",
        f"| 95th percentile frame interval | {p95_ms:.0f} ms |",
        f"| bytes per update frame after the snapshot (median, max) | "
        f"{statistics.median(update_bytes) if update_bytes else 0:.0f}, {max(update_bytes, default=0)} |",
        f"| snapshot frame bytes (median) | {statistics.median(v.snapshot_bytes for v in viewers):.0f} |",
        f"| steps per session in the run (median) | {statistics.median(steps):.0f} |",
        f"| scans per second per session at the end (median) | {statistics.median(scans):.1f} |",
        f"| server CPU (of one core) | {100 * result['cpu_s'] / duration_s:.0f} % |",
        f"| server peak memory (RSS) | {result['peak_rss_mb']:.0f} MB |",
        f"| graceful shutdown (8 final snapshots) | {result['shutdown_s']:.1f} s |",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(run(quick="--quick" in sys.argv))
