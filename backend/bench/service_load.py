"""Load on the live service: 8 simulated sessions with 3 WebSocket viewers each.

The server runs as a real subprocess (``python -m backend serve`` on 127.0.0.1),
so its CPU time and memory are its own (with those of any worker processes it
starts); the viewers are asyncio WebSocket clients in this process that decode
every frame. Sessions run as fast as possible (speed 0) with the wall-following
policy, so the machine is saturated.

The same run first measures one session alone on each world (same policy, same
viewers), so that the loaded figure has its yardstick: N sessions together should
deliver ``min(N, cores) x`` one session's scans per second, the aim being 80 % of
that. Scans per second are counted from the sessions' step counts over a window
after a warm-up. A separate process polls ``/api/health`` through the load (a
client in this process would share the viewers' interpreter lock and measure it).
The figures: scans per second (each, total, and against the yardstick), frames per
second per viewer (the server sends at most 30), the 95th percentile of the interval
between frames, the health check's latency, the server's CPU and memory.
"""

from __future__ import annotations

import asyncio
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from backend.bench.server_process import Server, request
from backend.service.frames import decode_frame

SESSIONS = 8
VIEWERS_PER_SESSION = 3
SHUTDOWN_LIMIT_S = 120.0  # a graceful stop that takes longer is cut short (and reported)
WORLDS = ("labyrinth", "office", "loops", "arena")
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
WARM_UP_S = 4.0  # after the start, before steps are counted (workers start, JIT caches load)
HEALTH_EVERY_S = 0.05
AIM = 0.8  # of min(N, cores) x one session's scans/s


@dataclass
class ViewerStats:
    frames: int = 0
    errors: int = 0
    snapshot_bytes: int = 0
    update_bytes: list[int] = field(default_factory=list)
    arrivals: list[float] = field(default_factory=list)


@dataclass
class Window:
    """What a load of sessions did over the measured window."""

    seconds: float
    steps: dict[str, int]  # steps per session within the window
    viewers: list[ViewerStats]
    health_ms: list[float]
    cpu_s: float  # the server's processes together
    main_cpu_s: float  # the server's main process alone (the event loop, the fan-out)
    rss_mb: float  # the server's processes together (PSS), the most seen

    def scans_per_s(self, session_id: str) -> float:
        return self.steps[session_id] / self.seconds

    @property
    def scans_per_cpu_s(self) -> float:
        """Scans per CPU-second of the server's processes: what the cores give, whatever
        share of them the machine's other work leaves."""
        return sum(self.steps.values()) / self.cpu_s if self.cpu_s > 0 else float("nan")


def run(quick: bool = False, threads: bool = False) -> str:
    """Measure and return the Markdown section ``## Service load``; ``threads``: the server
    runs every session in its own threads (``serve --session-threads``), for comparison."""
    single_s = 6.0 if quick else 20.0
    duration_s = 10.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as folder:
        result = _measure(Path(folder), single_s, duration_s, threads)
    return _report(result, single_s, duration_s, threads)


def _config(world: str, seed: int) -> dict[str, Any]:
    return {
        "world_id": world,
        "policy": "wall-follow",
        "particles": 100,
        "seed": seed,
        "max_steps": 100_000,
        "speed": 0,
    }


def _measure(folder: Path, single_s: float, duration_s: float, threads: bool) -> dict[str, Any]:
    server = Server(folder, ["--session-threads"] if threads else [])
    base = server.base
    try:
        single: dict[str, Window] = {}
        for world in WORLDS:  # one session alone on each world
            (session_id,) = _create(base, [_config(world, 0)])
            single[world] = asyncio.run(_load(server, [session_id], single_s))
            _delete(base, session_id)
        configs = [_config(WORLDS[i % len(WORLDS)], i) for i in range(SESSIONS)]
        ids = _create(base, configs)
        loaded = asyncio.run(_load(server, ids, duration_s))
        worlds = {i: c["world_id"] for i, c in zip(ids, configs, strict=True)}
        sessions = [request(f"{base}/api/sessions/{i}") for i in ids]
        peak_rss_mb = _peak_rss_mb(server.pid)
    finally:
        # A graceful stop: every session pauses and writes its final snapshot.
        shutdown_s = server.stop(SHUTDOWN_LIMIT_S)
    return {
        "single": single,
        "loaded": loaded,
        "worlds": worlds,
        "sessions": sessions,
        "peak_rss_mb": peak_rss_mb,
        "shutdown_s": shutdown_s,
    }


def _create(base: str, configs: list[dict[str, Any]]) -> list[str]:
    return [str(request(f"{base}/api/sessions", config)["id"]) for config in configs]


def _delete(base: str, session_id: str) -> None:
    message = urllib.request.Request(f"{base}/api/sessions/{session_id}", method="DELETE")
    with urllib.request.urlopen(message, timeout=120):
        pass


async def _load(server: Server, ids: list[str], duration_s: float) -> Window:
    """Start the sessions (a viewer of each sends start), warm up, then measure a window."""
    from websockets.asyncio.client import connect

    base = server.base
    stats = [ViewerStats() for _ in range(len(ids) * VIEWERS_PER_SESSION)]
    measuring = asyncio.Event()
    end = time.monotonic() + WARM_UP_S + duration_s

    async def viewer(session_id: str, record: ViewerStats, starter: bool) -> None:
        async with connect(
            f"ws://127.0.0.1:{server.port}/ws/sessions/{session_id}", max_size=None
        ) as ws:
            if starter:
                await ws.send(json.dumps({"type": "control", "action": "start"}))
            while (left := end - time.monotonic()) > 0:
                try:
                    data = await asyncio.wait_for(ws.recv(), timeout=left)
                except TimeoutError:
                    break
                assert isinstance(data, bytes)
                frame = decode_frame(data)
                if not measuring.is_set():
                    continue
                record.arrivals.append(time.monotonic())
                record.frames += 1
                if frame.type == "error":
                    record.errors += 1
                elif frame.type == "snapshot":
                    record.snapshot_bytes = len(data)
                else:
                    record.update_bytes.append(len(data))

    async def window() -> tuple[float, dict[str, int], float, float, float, list[float]]:
        await asyncio.sleep(WARM_UP_S)
        health = _HealthPoller(base, duration_s)
        cpu_before = _tree_cpu_seconds(server.pid)
        main_before = _cpu_seconds(server.pid)
        steps_before = await asyncio.to_thread(_steps, base, ids)
        started = time.monotonic()
        measuring.set()
        rss_mb = 0.0
        while time.monotonic() < end - 0.5:
            rss_mb = max(rss_mb, _tree_pss_mb(server.pid))
            await asyncio.sleep(1.0)
        steps_after = await asyncio.to_thread(_steps, base, ids)
        seconds = time.monotonic() - started
        cpu_s = _tree_cpu_seconds(server.pid) - cpu_before
        main_cpu_s = _cpu_seconds(server.pid) - main_before
        latencies = await asyncio.to_thread(health.result)
        delta = {i: steps_after[i] - steps_before[i] for i in ids}
        return seconds, delta, cpu_s, main_cpu_s, rss_mb, latencies

    tasks = []
    for index, session_id in enumerate(ids):
        for k in range(VIEWERS_PER_SESSION):
            record = stats[index * VIEWERS_PER_SESSION + k]
            tasks.append(viewer(session_id, record, starter=k == 0))
    measured, *results = await asyncio.gather(window(), *tasks, return_exceptions=True)
    if isinstance(measured, BaseException):
        raise measured
    for record, outcome in zip(stats, results, strict=True):
        if isinstance(outcome, BaseException):
            record.errors += 1
    seconds, delta, cpu_s, main_cpu_s, rss_mb, latencies = cast(
        tuple[float, dict[str, int], float, float, float, list[float]], measured
    )
    return Window(seconds, delta, stats, latencies, cpu_s, main_cpu_s, rss_mb)


def _steps(base: str, ids: list[str]) -> dict[str, int]:
    return {i: int(request(f"{base}/api/sessions/{i}")["steps"]) for i in ids}


_POLLER = """
import json, sys, time, urllib.request
url, seconds, every = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
out = []
end = time.monotonic() + seconds
while time.monotonic() < end:
    began = time.perf_counter()
    with urllib.request.urlopen(url, timeout=30) as reply:
        reply.read()
    out.append(1000 * (time.perf_counter() - began))
    time.sleep(max(0.0, every - (time.perf_counter() - began)))
print(json.dumps(out))
"""


class _HealthPoller:
    """``GET /api/health`` every HEALTH_EVERY_S from a process of its own; latencies in ms."""

    def __init__(self, base: str, seconds: float) -> None:
        self._process = subprocess.Popen(
            [
                sys.executable,
                "-c",
                _POLLER,
                f"{base}/api/health",
                str(seconds),
                str(HEALTH_EVERY_S),
            ],
            stdout=subprocess.PIPE,
        )

    def result(self) -> list[float]:
        out, _ = self._process.communicate(timeout=120)
        return [float(v) for v in json.loads(out)]


def _tree(pid: int) -> list[int]:
    """``pid`` and every live process below it (the server's session workers)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(parent, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        current = todo.pop()
        out.append(current)
        todo.extend(children.get(current, []))
    return out


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime + stime


def _tree_cpu_seconds(pid: int) -> float:
    """CPU time of the server and its live workers, and of the workers that have ended."""
    total = 0.0
    for member in _tree(pid):
        try:
            fields = Path(f"/proc/{member}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += sum(int(v) for v in fields[11:15]) / CLOCK_TICKS  # utime stime cutime cstime
    return total


def _tree_pss_mb(pid: int) -> float:
    """Memory of the server and its workers together: the proportional set size, so that
    the pages the workers share (forked from one process) count once."""
    total_kib = 0
    for member in _tree(pid):
        try:
            lines = Path(f"/proc/{member}/smaps_rollup").read_text().splitlines()
        except OSError:
            continue
        total_kib += sum(int(line.split()[1]) for line in lines if line.startswith("Pss:"))
    return total_kib / 1024


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _quantile(values: list[float], q: int) -> float:
    """The q-th percentile; NaN with too few values."""
    if len(values) < 2:
        return float("nan")
    return statistics.quantiles(values, n=100, method="inclusive")[q - 1]


def _report(result: dict[str, Any], single_s: float, duration_s: float, threads: bool) -> str:
    loaded: Window = result["loaded"]
    windows: dict[str, Window] = result["single"]
    single = {w: window.scans_per_s(next(iter(window.steps))) for w, window in windows.items()}
    alone_per_cpu_s = statistics.mean(window.scans_per_cpu_s for window in windows.values())
    worlds: dict[str, str] = result["worlds"]
    viewers = loaded.viewers
    fps = [v.frames / loaded.seconds for v in viewers]
    intervals = [b - a for v in viewers for a, b in zip(v.arrivals, v.arrivals[1:], strict=False)]
    update_bytes = [b for v in viewers for b in v.update_bytes]
    errors = sum(v.errors for v in viewers)
    rates = [loaded.scans_per_s(i) for i in worlds]
    total = sum(rates)
    cores = os.cpu_count() or 1
    # The yardstick: each loaded session's world alone, scaled to the cores there are.
    alone = statistics.mean(single[w] for w in worlds.values())
    yardstick = min(len(worlds), cores) * alone
    health = loaded.health_ms
    singles = ", ".join(f"{w} {single[w]:.0f}" for w in WORLDS)
    lines = [
        "## Service load",
        "",
        f"{SESSIONS} simulated sessions (wall-follow, 100 particles, speed 0: as fast as possible, "
        f"worlds {', '.join(WORLDS)}), {VIEWERS_PER_SESSION} WebSocket viewers each, "
        f"{duration_s:.0f} s after a {WARM_UP_S:.0f} s warm-up; before that, one session alone "
        f"on each world for {single_s:.0f} s, with its viewers. The server is a separate process "
        "(CPU and memory include its session workers); the viewers decode every frame in the "
        f"benchmark's process, on the same {cores} cores; `/api/health` is polled every "
        f"{1000 * HEALTH_EVERY_S:.0f} ms from another process. Sessions run "
        + (
            "in threads of the server (`serve --session-threads`)."
            if threads
            else "in a worker process each (`serve`'s default)."
        ),
        "",
        "| figure | value |",
        "|---|---|",
        f"| one session alone, scans/s ({singles}) | mean {alone:.0f} |",
        f"| loaded: scans/s per session (median, min) | {statistics.median(rates):.1f}, "
        f"{min(rates):.1f} |",
        f"| loaded: scans/s in all | {total:.0f} |",
        f"| against min({len(worlds)}, {cores} cores) x alone = {yardstick:.0f} | "
        f"{100 * total / yardstick:.0f} % (aim {100 * AIM:.0f} %) |",
        f"| errors (error frames or failed connections) | {errors} |",
        f"| frames per second per viewer (median, min) | {statistics.median(fps):.1f}, "
        f"{min(fps):.1f} |",
        f"| 95th percentile frame interval | {1000 * _quantile(intervals, 95):.0f} ms |",
        f"| `/api/health` latency p50, p99, max | {_quantile(health, 50):.1f}, "
        f"{_quantile(health, 99):.1f}, {max(health, default=float('nan')):.1f} ms |",
        f"| bytes per update frame after the snapshot (median, max) | "
        f"{statistics.median(update_bytes) if update_bytes else 0:.0f}, "
        f"{max(update_bytes, default=0)} |",
        f"| scans per CPU-second of the server's processes: alone (mean), loaded | "
        f"{alone_per_cpu_s:.0f}, {loaded.scans_per_cpu_s:.0f} |",
        f"| server CPU (of one core): all its processes, its main process | "
        f"{100 * loaded.cpu_s / loaded.seconds:.0f} %, "
        f"{100 * loaded.main_cpu_s / loaded.seconds:.0f} % |",
        f"| server memory (PSS of its processes together, most seen; main process peak RSS) | "
        f"{loaded.rss_mb:.0f} MB; {result['peak_rss_mb']:.0f} MB |",
        f"| graceful shutdown ({SESSIONS} final snapshots) | {result['shutdown_s']:.1f} s |",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(run(quick="--quick" in sys.argv, threads="--threads" in sys.argv))
