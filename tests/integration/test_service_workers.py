"""The real server (``python -m backend serve``) runs simulated sessions in worker processes
of their own: they step beside it, and none outlives it, whether it stops gracefully or is
killed with SIGKILL (a worker ends when its pipe to the server closes)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from backend.bench.server_process import Server, request

LIMIT_S = 60.0
CONFIG = {
    "world_id": "arena",
    "policy": "wall-follow",
    "particles": 20,
    "seed": 3,
    "max_steps": 100_000,
    "speed": 0,
}


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (zombies, ended but not reaped, do not count)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def alive(pids: set[int]) -> set[int]:
    out = set()
    for pid in pids:
        try:
            os.kill(pid, 0)
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (ProcessLookupError, OSError):
            continue
        if state != "Z":
            out.add(pid)
    return out


def wait_for(condition: object, what: str) -> None:
    deadline = time.monotonic() + LIMIT_S
    while time.monotonic() < deadline:
        if condition():  # type: ignore[operator]
            return
        time.sleep(0.05)
    raise AssertionError(f"{what} did not happen within {LIMIT_S:.0f} s")


def start_session(server: Server) -> str:
    session_id = str(request(f"{server.base}/api/sessions", CONFIG)["id"])
    request(f"{server.base}/api/sessions/{session_id}/control", {"action": "start"})
    wait_for(
        lambda: request(f"{server.base}/api/sessions/{session_id}")["steps"] >= 20,
        "20 steps",
    )
    return session_id


def test_workers_end_when_the_server_is_killed(tmp_path: Path) -> None:
    server = Server(tmp_path)
    try:
        start_session(server)
        start_session(server)
        workers = descendants(server.pid)
        # a worker per session, and the process they are forked from
        assert len(workers) >= 3, workers
        server.process.send_signal(signal.SIGKILL)
        server.process.wait(timeout=LIMIT_S)
        wait_for(lambda: not alive(workers), "every worker ending")
    finally:
        if server.process.poll() is None:
            server.process.kill()


def test_a_graceful_stop_leaves_no_worker_and_the_session_carries_on_after(
    tmp_path: Path,
) -> None:
    server = Server(tmp_path)
    session_id = start_session(server)
    workers = descendants(server.pid)
    server.stop(LIMIT_S)  # SIGTERM: every session pauses and writes its final snapshot
    assert (tmp_path / "sessions" / session_id / "map" / "map.npy").is_file()
    wait_for(lambda: not alive(workers), "every worker ending")

    again = Server(tmp_path)
    try:
        record = request(f"{again.base}/api/sessions/{session_id}")
        assert record["state"] == "paused"
        wait_for(
            lambda: (
                "rebuilt from its log at step"
                in (request(f"{again.base}/api/sessions/{session_id}")["error"] or "")
            ),
            "the rebuild",
        )
        steps = request(f"{again.base}/api/sessions/{session_id}")["steps"]
        assert steps >= 20
        request(f"{again.base}/api/sessions/{session_id}/control", {"action": "step"})
        assert request(f"{again.base}/api/sessions/{session_id}")["steps"] == steps + 1
        workers = descendants(again.pid)
    finally:
        again.stop(LIMIT_S)
    wait_for(lambda: not alive(workers), "every worker ending")
