"""A full disk, for real: the data directory on a small tmpfs, filled up. Uploads answer 507
and leave no partial file; deleting still works (the reserve gives SQLite its room back);
once space is free again the server takes uploads again."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.cli import main as cli
from backend.service import disk_space
from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.disk_space import RESERVE_FILE
from tests.support.maps import room_png

SERVER = "http://127.0.0.1"
DISK_BYTES = 32 * 1024 * 1024
FULL_RESERVE_BYTES = 8 * 1024 * 1024  # the server's own reserve (tests/conftest.py shrinks it)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 32 MB tmpfs: a real file system that fills up (needs root, as CI and make test run)."""
    mount_point = tmp_path / "disk"
    mount_point.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={DISK_BYTES}", "tmpfs", str(mount_point)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode != 0:
        pytest.skip(
            f"a disk-full test needs to mount a small tmpfs (root): {mounted.stderr.strip()}"
        )
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


def fill(disk: Path, leave_bytes: int) -> Path:
    """Fill the disk, then give ``leave_bytes`` of it back (a session may write meanwhile)."""
    filler = disk / "filler"
    with filler.open("wb", buffering=0) as stream:  # nothing left to flush at the end
        try:
            while True:
                stream.write(b"\0" * 4096)
                stream.flush()
        except OSError:
            pass
        os.ftruncate(stream.fileno(), max(0, os.fstat(stream.fileno()).st_size - leave_bytes))
    return filler


def test_a_full_disk_refuses_uploads_in_words_and_deletes_still_work(
    small_disk: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(disk_space, "RESERVE_BYTES", FULL_RESERVE_BYTES)
    data_dir = small_disk / "data"
    app = create_app(data_dir, small_disk / "none")
    with TestClient(app, base_url=SERVER) as c:
        assert (data_dir / RESERVE_FILE).stat().st_size == FULL_RESERVE_BYTES
        body = {"world_id": "arena", "particles": 5, "max_steps": 3}
        sessions = [c.post("/api/sessions", json=body).json()["id"] for _ in range(3)]
        filler = fill(small_disk, leave_bytes=0)

        image = room_png(300, 300, wall_px=3)
        reply = c.post("/api/worlds", files={"image": ("big.png", image, "image/png")})
        assert reply.status_code == 507 and "disk" in reply.json()["detail"]
        assert list((data_dir / "worlds").iterdir()) == []  # no partial file
        log = c.post("/api/logs", files={"log": ("x.jsonl", b"x" * 200_000, "text/plain")})
        assert log.status_code == 507
        assert list((data_dir / "logs").iterdir()) == []

        for session_id in sessions:  # the reserve gives SQLite room to record the deletes
            assert c.delete(f"/api/sessions/{session_id}").status_code == 204
        assert c.get("/api/sessions").json() == []

        filler.unlink()  # room again: the reserve comes back first, then uploads work
        assert (
            c.post("/api/worlds", files={"image": ("big.png", image, "image/png")}).status_code
            == 201
        )
        assert (data_dir / RESERVE_FILE).stat().st_size == FULL_RESERVE_BYTES


@pytest.mark.parametrize(
    ("snapshot_interval_s", "leave_bytes"),
    # No room at all and no snapshot due: the next log line fails. Room for a few log lines
    # (about 600 bytes each) but not for a snapshot's files: the periodic snapshot fails.
    [(60.0, 0), (0.2, 24 * 1024)],
    ids=["the log write finds the disk full", "a periodic snapshot finds it full"],
)
def test_a_running_session_pauses_on_a_full_disk_and_carries_on_once_there_is_room(
    small_disk: Path,
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    snapshot_interval_s: float,
    leave_bytes: int,
) -> None:
    monkeypatch.setattr(disk_space, "RESERVE_BYTES", FULL_RESERVE_BYTES)
    data_dir = small_disk / "data"
    settings = ServiceSettings(snapshot_interval_s=snapshot_interval_s)
    app = create_app(data_dir, small_disk / "none", settings)
    body = {"world_id": "arena", "particles": 10, "max_steps": 100_000, "autostart": True}
    with TestClient(app, base_url=SERVER) as c:
        session_id = c.post("/api/sessions", json=body).json()["id"]
        url = f"/api/sessions/{session_id}"
        wait(lambda: c.get(url).json()["steps"] >= 5)
        filler = fill(small_disk, leave_bytes=leave_bytes)
        wait(lambda: c.get(url).json()["state"] != "running")
        paused = c.get(url).json()
        assert paused["state"] == "paused" and "disk" in paused["error"], paused
        steps = paused["steps"]
        assert c.get(f"{url}/map.pgm").status_code == 200  # the final snapshot found room
        refused = c.post(f"{url}/control", json={"action": "start"})
        assert refused.status_code == 507 and "disk" in refused.json()["detail"]

        filler.unlink()
        assert c.post(f"{url}/control", json={"action": "start"}).status_code == 200
        wait(lambda: c.get(url).json()["steps"] >= steps + 5)
        c.post(f"{url}/control", json={"action": "pause"})
        log = c.get(f"{url}/log.jsonl").content
        live_map = c.get(f"{url}/map.npy").content
        config = c.get(url).json()["settings"]
    # The log is one whole run: the offline runner maps it to exactly the live map.
    (tmp_path / "run.jsonl").write_bytes(log)
    out = tmp_path / "offline"
    args = ["slam", str(tmp_path / "run.jsonl"), "--out", str(out)]
    assert cli([*args, "--particles", str(config["particles"]), "--seed", str(config["seed"])]) == 0
    assert (out / "map.npy").read_bytes() == live_map


def wait(condition: Callable[[], bool], limit_s: float = 60.0) -> None:
    deadline = time.monotonic() + limit_s
    while not condition():
        assert time.monotonic() < deadline, "the session did not get there"
        time.sleep(0.05)
