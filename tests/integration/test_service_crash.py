"""Kill -9 the real server mid-run, restart it, and check that nothing it had saved is lost,
and that the session which was running carries on: paused, rebuilt from its log, and
mapping after Start exactly what an offline replay of its whole log maps."""

from __future__ import annotations

import io
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

from backend.export.map_files import FILE_NAMES
from backend.logs.open_log import open_log
from backend.service.storage import Storage

SNAPSHOT_INTERVAL_S = 5.0  # ServiceSettings' default, which `serve` uses


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Server:
    def __init__(self, data_dir: Path, log_path: Path) -> None:
        self.port = free_port()
        self.headers: dict[str, str] = {}
        self.log = log_path.open("ab")
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "backend",
                "serve",
                "--port",
                str(self.port),
                "--data-dir",
                str(data_dir),
            ],
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            assert self.process.poll() is None, log_path.read_text()
            try:
                self.get("/api/health")
                # The server made its sign-in token in the data directory on first start.
                token = (data_dir / "token").read_text().strip()
                self.headers = {"Authorization": f"Bearer {token}"}
                return
            except OSError:
                time.sleep(0.1)
        raise AssertionError("the server did not come up")

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def get(self, path: str) -> Any:
        request = urllib.request.Request(self.url(path), headers=self.headers)
        with urllib.request.urlopen(request, timeout=10) as reply:
            return json.load(reply)

    def download(self, path: str) -> bytes:
        request = urllib.request.Request(self.url(path), headers=self.headers)
        with urllib.request.urlopen(request, timeout=30) as reply:
            return bytes(reply.read())

    def post(self, path: str, body: dict[str, Any]) -> Any:
        request = urllib.request.Request(
            self.url(path),
            data=json.dumps(body).encode(),
            headers={"Content-Type": "application/json", **self.headers},
            method="POST",
        )
        with urllib.request.urlopen(request, timeout=30) as reply:
            return json.load(reply)

    def kill(self) -> float:
        self.process.send_signal(signal.SIGKILL)
        killed_at = time.time()
        self.process.wait(timeout=10)
        return killed_at

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            self.process.wait(timeout=20)
        self.log.close()


def wait_until(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_kill_9_and_restart_keeps_every_session_and_the_running_one_carries_on(
    tmp_path: Path,
) -> None:
    data_dir = tmp_path / "data"
    log_path = tmp_path / "server.log"
    server = Server(data_dir, log_path)
    try:
        body = {"world_id": "arena", "particles": 20, "seed": 2, "speed": 0}
        finished = server.post("/api/sessions", {**body, "max_steps": 15, "autostart": True})["id"]
        wait_until(
            lambda: server.get(f"/api/sessions/{finished}")["state"] == "finished", 60, "the run"
        )
        finished_files = {
            name: server.download(f"/api/sessions/{finished}/{name}")
            for name in (*FILE_NAMES, "map.zip", "log.jsonl")
        }

        running = server.post(
            "/api/sessions",
            {**body, "max_steps": 100_000, "policy": "wall-follow", "autostart": True},
        )["id"]
        idle = server.post("/api/sessions", {**body, "max_steps": 10})["id"]
        # Run long enough for a periodic snapshot after the first one.
        wait_until(
            lambda: (server.get(f"/api/sessions/{running}")["snapshot_at"] or 0) > 0,
            30,
            "a snapshot",
        )
        time.sleep(SNAPSHOT_INTERVAL_S + 2.5)
        assert server.get(f"/api/sessions/{running}")["state"] == "running"
        killed_at = server.kill()
    finally:
        server.stop()

    # What the crash left on disk, before the restart rebuilds anything.
    storage = Storage(data_dir)
    stored = storage.get_session(running)
    storage.close()
    assert stored is not None and stored.state == "running" and stored.snapshot_at is not None
    age_s = killed_at - stored.snapshot_at
    assert 0 <= age_s <= SNAPSHOT_INTERVAL_S + 0.5, age_s  # periodic snapshots up to the end
    map_dir = data_dir / "sessions" / running / "map"
    assert (map_dir / "map.npy").is_file()
    # A snapshot saved while running has no quads tree (it is made from map.npy on demand).
    assert not (map_dir / "map_quadtree.pickle").exists()
    logged_steps = sum(1 for _ in open_log(data_dir / "sessions" / running / "log.jsonl").steps)
    assert logged_steps > stored.steps > 0  # the log is flushed every step, the record lags

    restarted_at = time.time()
    server = Server(data_dir, log_path)
    try:
        listed = {s["id"]: s for s in server.get("/api/sessions")}
        assert set(listed) == {finished, running, idle}
        assert listed[finished]["state"] == "finished" and listed[finished]["steps"] == 15
        for name, content in finished_files.items():
            assert server.download(f"/api/sessions/{finished}/{name}") == content, name
        assert listed[idle]["state"] == "created" and listed[idle]["live"]

        # The running session is back, paused and live, rebuilt from its log in the background.
        crashed = listed[running]
        assert crashed["state"] == "paused" and crashed["live"]
        assert "server stopped while this session was running" in crashed["error"]
        wait_until(
            lambda: (server.get(f"/api/sessions/{running}")["snapshot_at"] or 0) > restarted_at,
            60,
            "the rebuilt session's snapshot",
        )
        rebuilt = server.get(f"/api/sessions/{running}")
        assert (rebuilt["state"], rebuilt["steps"]) == ("paused", logged_steps)
        assert f"rebuilt from its log at step {logged_steps}" in rebuilt["error"]
        pgm = server.download(f"/api/sessions/{running}/map.pgm")
        assert pgm.startswith(b"P5")
        csv_rows = server.download(f"/api/sessions/{running}/trajectory.csv").decode().splitlines()
        assert csv_rows[0] == "t,x,y,theta" and len(csv_rows) == 1 + logged_steps
        assert len(server.download(f"/api/sessions/{running}/map.zip")) > 0
        tree = pickle.loads(server.download(f"/api/sessions/{running}/map_quadtree.pickle"))
        matrix = np.load(io.BytesIO(server.download(f"/api/sessions/{running}/map.npy")))
        occupied = sum(1 for point in tree if point.data == "OCCUPIED")
        assert occupied == int(np.count_nonzero(matrix == 100)) > 0

        # Start carries on in the same log; after a pause the map is the replay of all of it.
        server.post(f"/api/sessions/{running}/control", {"action": "start"})
        wait_until(
            lambda: server.get(f"/api/sessions/{running}")["steps"] >= logged_steps + 20,
            60,
            "steps after the restart",
        )
        paused = server.post(f"/api/sessions/{running}/control", {"action": "pause"})
        assert paused["state"] == "paused" and paused["error"] is None
        log_file = tmp_path / "resumed.jsonl"
        log_file.write_bytes(server.download(f"/api/sessions/{running}/log.jsonl"))
        live_files = {
            name: server.download(f"/api/sessions/{running}/{name}")
            for name in ("map.pgm", "map.npy", "trajectory.csv")
        }
        replayed = tmp_path / "replayed"
        subprocess.run(
            [sys.executable, "-m", "backend", "slam", str(log_file), "--out", str(replayed),
             "--particles", "20", "--seed", "2"],
            check=True, capture_output=True,
        )  # fmt: skip
        lines = log_file.read_text().splitlines()
        assert len(lines) == 1 + paused["steps"]  # one header, one line per step: one run
        for name, content in live_files.items():
            assert (replayed / name).read_bytes() == content, name

        try:
            server.download(f"/api/sessions/{idle}/map.pgm")
            raise AssertionError("an idle session has no map")
        except urllib.error.HTTPError as error:
            assert error.code == 404
        # The data directory holds only server-made names.
        assert sorted(os.listdir(data_dir / "sessions")) == sorted([finished, running, idle])
    finally:
        server.stop()
