"""The data directory cannot be filled through the API: worlds, logs and sessions are
counted and their bytes summed against ServiceSettings.storage_quota (507 in words), and
worlds and logs can be deleted to make room; decoded worlds are cached up to a bound."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.service import worlds as worlds_module
from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.disk_space import RESERVE_FILE
from backend.service.storage import StorageQuota
from tests.support.maps import room_png

SERVER = "http://127.0.0.1"


def client_with(tmp_path: Path, quota: StorageQuota) -> TestClient:
    settings = ServiceSettings(storage_quota=quota)
    return TestClient(create_app(tmp_path / "data", tmp_path / "none", settings), base_url=SERVER)


def upload(client: TestClient) -> object:
    return client.post("/api/worlds", files={"image": ("room.png", room_png(), "image/png")})


def recorded_log(client: TestClient) -> bytes:
    session = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 5, "max_steps": 2}
    )
    session_id = session.json()["id"]
    client.post(f"/api/sessions/{session_id}/control", json={"action": "step"})
    return client.get(f"/api/sessions/{session_id}/log.jsonl").content


def test_worlds_beyond_the_quota_are_refused_until_one_is_deleted(tmp_path: Path) -> None:
    with client_with(tmp_path, StorageQuota(max_worlds=2)) as c:
        first, second = upload(c), upload(c)
        assert first.status_code == second.status_code == 201  # type: ignore[attr-defined]
        third = upload(c)
        assert third.status_code == 507  # type: ignore[attr-defined]
        assert "at most 2 worlds" in third.json()["detail"]  # type: ignore[attr-defined]
        world_id = first.json()["id"]  # type: ignore[attr-defined]
        assert c.delete(f"/api/worlds/{world_id}").status_code == 204
        assert c.get(f"/api/worlds/{world_id}").status_code == 404
        assert not (tmp_path / "data" / "worlds" / f"{world_id}.png").exists()
        assert upload(c).status_code == 201  # type: ignore[attr-defined]


def test_bundled_worlds_and_worlds_in_use_stay(tmp_path: Path) -> None:
    with client_with(tmp_path, StorageQuota()) as c:
        bundled = c.delete("/api/worlds/arena")
        assert bundled.status_code == 409 and "bundled" in bundled.json()["detail"]
        world_id = upload(c).json()["id"]  # type: ignore[attr-defined]
        body = {"world_id": world_id, "particles": 5, "max_steps": 100_000, "autostart": True}
        session_id = c.post("/api/sessions", json=body).json()["id"]
        in_use = c.delete(f"/api/worlds/{world_id}")
        assert in_use.status_code == 409 and session_id in in_use.json()["detail"]
        c.post(f"/api/sessions/{session_id}/control", json={"action": "stop"})
        assert c.delete(f"/api/worlds/{world_id}").status_code == 204
        assert c.delete(f"/api/worlds/{world_id}").status_code == 404


def test_logs_and_sessions_have_quotas_and_logs_can_be_deleted(tmp_path: Path) -> None:
    with client_with(tmp_path, StorageQuota(max_logs=1, max_sessions=3)) as c:
        log = recorded_log(c)  # one session
        first = c.post("/api/logs", files={"log": ("run.jsonl", log, "application/octet-stream")})
        assert first.status_code == 201
        refused = c.post("/api/logs", files={"log": ("run.jsonl", log, "application/octet-stream")})
        assert refused.status_code == 507 and "at most 1 logs" in refused.json()["detail"]
        assert len(list((tmp_path / "data" / "logs").iterdir())) == 1  # nothing left behind
        assert c.delete(f"/api/logs/{first.json()['id']}").status_code == 204
        assert list((tmp_path / "data" / "logs").iterdir()) == []
        body = {"world_id": "arena", "particles": 5}
        assert [c.post("/api/sessions", json=body).status_code for _ in range(3)] == [201, 201, 507]


def test_the_data_directory_has_a_byte_quota(tmp_path: Path) -> None:
    with client_with(tmp_path, StorageQuota(max_data_bytes=200 * 1024)) as c:
        statuses = [upload(c).status_code for _ in range(40)]  # type: ignore[attr-defined]
        assert 201 in statuses and statuses[-1] == 507
        files = [p for p in (tmp_path / "data").rglob("*") if p.is_file()]
        used = sum(p.stat().st_size for p in files if p.name != RESERVE_FILE)  # room kept apart
        # Over by at most the last world's files and its database pages.
        assert used <= 200 * 1024 + 8 * 1024


@pytest.fixture
def small_cache(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    monkeypatch.setattr(worlds_module, "CACHED_WORLDS", 3)
    yield 3


def test_decoded_worlds_are_cached_least_recently_used_first(
    tmp_path: Path, small_cache: int
) -> None:
    with client_with(tmp_path, StorageQuota()) as c:
        ids = [upload(c).json()["id"] for _ in range(6)]  # type: ignore[attr-defined]
        for world_id in ids:
            assert c.get(f"/api/worlds/{world_id}").status_code == 200
        catalogue = c.app.state.worlds  # type: ignore[attr-defined]
        assert list(catalogue._cache) == ids[-small_cache:]
        assert c.get(f"/api/worlds/{ids[0]}").status_code == 200  # loaded again from disk
        assert list(catalogue._cache)[-1] == ids[0] and len(catalogue._cache) == small_cache


def test_serve_takes_the_quota_from_its_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from backend.cli import main as cli

    assert cli(["serve", "--data-dir", str(tmp_path), "--max-stored-worlds", "0"]) == 2
    assert "at least 1" in capsys.readouterr().out


def test_open_sessions_are_bounded_and_ended_ones_make_room(tmp_path: Path) -> None:
    """Each open session holds a log file and a simulator: 300 of them once ran the server
    out of file descriptors."""
    settings = ServiceSettings(max_open_sessions=3)
    app = create_app(tmp_path / "data", tmp_path / "none", settings)
    body = {"world_id": "arena", "particles": 5, "max_steps": 3}
    with TestClient(app, base_url=SERVER) as c:
        ids = [c.post("/api/sessions", json=body).json()["id"] for _ in range(3)]
        refused = c.post("/api/sessions", json=body)
        assert refused.status_code == 429 and "3 sessions are open" in refused.json()["detail"]
        c.post(f"/api/sessions/{ids[0]}/control", json={"action": "stop"})
        assert c.post("/api/sessions", json=body).status_code == 201
