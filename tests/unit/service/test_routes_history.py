"""GET /api/sessions/{id}/history: a session's figures step by step, with the best path's pose,
live and after a restart (from the snapshot's history.json), and ?since= for polling."""

from __future__ import annotations

import asyncio
import inspect
import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.session_state import SessionState
from backend.service.stats_history import FIGURES, HISTORY_FILE
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only
SETTINGS = ServiceSettings(max_running_sessions=2, max_particles=50, max_steps=500)
COLUMNS = ("steps", *FIGURES, "pose", "truth")

# The session saves its live view's history with each snapshot (history= in
# Session._save_snapshot); until it does, a restarted server has none to show.
saves_history = pytest.mark.skipif(
    "history=" not in inspect.getsource(Session._save_snapshot),
    reason="backend/service/session.py does not pass history= to snapshots.write_snapshot yet",
)


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"


def serve(data_dir: Path) -> TestClient:
    app = create_app(data_dir, frontend_dist=data_dir.parent / "none", settings=SETTINGS)
    return TestClient(app, base_url=LOOPBACK_URL)


@pytest.fixture
def client(data_dir: Path) -> Iterator[TestClient]:
    with serve(data_dir) as c:
        yield c


def create(client: TestClient, **body: object) -> str:
    reply = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 10, "max_steps": 5, **body}
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def run_to_the_end(client: TestClient, session_id: str) -> dict:
    assert client.post(f"/api/sessions/{session_id}/control", json={"action": "start"}).is_success
    for _ in range(2000):
        info = client.get(f"/api/sessions/{session_id}").json()
        if info["state"] == "finished" and not info["saving_map"]:
            return dict(info)
        time.sleep(0.01)
    raise AssertionError(f"the session did not finish: {info}")


def history(client: TestClient, session_id: str, **query: object) -> dict:
    reply = client.get(f"/api/sessions/{session_id}/history", params=query)
    assert reply.status_code == 200, reply.text
    body = dict(reply.json())
    assert all(len(body[name]) == len(body["steps"]) for name in COLUMNS)
    return body


def trajectory(client: TestClient, session_id: str) -> list[list[float]]:
    text = client.get(f"/api/sessions/{session_id}/trajectory.csv").text
    return [[float(v) for v in line.split(",")] for line in text.splitlines()[1:]]


def test_a_simulated_session_has_a_row_per_step_with_its_pose(client: TestClient) -> None:
    session_id = create(client, max_steps=12)
    before = history(client, session_id)
    assert before["steps"] == [] and before["last_step"] is None and before["live"] is True
    info = run_to_the_end(client, session_id)
    body = history(client, session_id)
    assert body["session"] == session_id and body["stride"] == 1 and body["max_rows"] == 20_000
    assert body["steps"] == list(range(12)) and body["last_step"] == 11
    assert all(error is not None and 0 <= error < 0.3 for error in body["position_error_m"])
    assert all(0 < coverage <= 1 for coverage in body["coverage"])
    assert all(0 < ess <= 10 for ess in body["effective_sample_size"])
    assert all(rate is not None and rate > 0 for rate in body["scans_per_s"][1:])
    times = body["robot_time_s"]
    assert times == sorted(times) and times[-1] == pytest.approx(
        info["stats"]["robot_time_s"], abs=1e-3
    )
    assert body["known_area_m2"][-1] == pytest.approx(info["stats"]["known_area_m2"], abs=1e-4)
    assert all(xy is not None for xy in body["truth"])
    # The pose at each step is the saved trajectory's row of that step (the final best path).
    rows = trajectory(client, session_id)
    assert len(rows) == 12
    for pose, row in zip(body["pose"], rows, strict=True):
        assert pose == pytest.approx(row[1:], abs=1e-4)


def test_since_answers_only_the_newer_steps(client: TestClient) -> None:
    session_id = create(client, max_steps=8)
    run_to_the_end(client, session_id)
    full = history(client, session_id)
    newer = history(client, session_id, since=5)
    assert newer["steps"] == [6, 7] and newer["last_step"] == 7
    for name in COLUMNS:
        assert newer[name] == full[name][6:], name
    assert history(client, session_id, since=-1) == full
    none = history(client, session_id, since=7)
    assert none["steps"] == [] and none["pose"] == [] and none["last_step"] == 7
    reply = client.get(f"/api/sessions/{session_id}/history", params={"since": "soon"})
    assert reply.status_code == 422 and "since" in reply.json()["detail"]


def test_unknown_sessions_are_404_with_words(client: TestClient) -> None:
    reply = client.get("/api/sessions/0123456789abcdef0123456789abcdef/history")
    assert reply.status_code == 404
    assert reply.json()["detail"].startswith("no session with id")
    assert "GET /api/sessions" in reply.json()["detail"]
    # The downloads next to it are still the downloads.
    session_id = create(client)
    assert client.get(f"/api/sessions/{session_id}/history.json").status_code == 404


def test_off_the_simulator_there_is_no_error_or_coverage(client: TestClient) -> None:
    recorded = create(client, max_steps=6)
    run_to_the_end(client, recorded)
    lines = client.get(f"/api/sessions/{recorded}/log.jsonl").text.splitlines()
    header = json.loads(lines[0])
    header["world"] = "a world this server does not have"
    steps = [json.loads(line) for line in lines[1:]]
    for step in steps:
        step.pop("truth", None)
    log = "\n".join(json.dumps(line) for line in [header, *steps]) + "\n"
    reply = client.post("/api/logs", files={"log": ("run.jsonl", log, "application/jsonl")})
    assert reply.status_code == 201, reply.text
    replay = create(client, world_id=None, log_id=reply.json()["id"], max_steps=100)
    run_to_the_end(client, replay)
    body = history(client, replay)
    assert body["steps"] == list(range(6))
    assert body["position_error_m"] == [None] * 6 and body["coverage"] == [None] * 6
    assert body["truth"] == [None] * 6
    assert all(ess is not None for ess in body["effective_sample_size"])
    assert all(pose is not None for pose in body["pose"])


@saves_history
def test_a_finished_session_keeps_its_history_after_a_restart(data_dir: Path) -> None:
    with serve(data_dir) as c:
        session_id = create(c, max_steps=10)
        run_to_the_end(c, session_id)
        live = history(c, session_id)
        folder = data_dir / "sessions" / session_id / "map"
        assert (folder / HISTORY_FILE).is_file()
        zipped = c.get(f"/api/sessions/{session_id}/map.zip").content
        assert HISTORY_FILE.encode() not in zipped  # not one of the downloads
    with serve(data_dir) as c:
        assert c.get(f"/api/sessions/{session_id}").json()["live"] is False
        stored = history(c, session_id)
        assert stored == {**live, "live": False}
        assert history(c, session_id, since=7)["steps"] == [8, 9]


@saves_history
def test_a_running_session_rebuilt_after_a_crash_has_its_saved_figures(data_dir: Path) -> None:
    storage = Storage(data_dir)
    manager = SessionManager(storage, WorldCatalogue(storage), SETTINGS)
    config = SessionConfig(world_id="arena", policy="wall-follow", particles=10, max_steps=40)
    session = manager.create(config)

    async def step(times: int) -> None:
        for _ in range(times):
            await session.step()
        await session.map_files_ready()

    asyncio.run(step(6))
    before = session.view.history_columns()
    assert before["steps"] == list(range(6))
    assert all(rate is not None for rate in before["scans_per_s"][1:])
    # Left as a kill -9 leaves it: stored as running, its files as they are.
    storage.update_session(session.id, state=SessionState.RUNNING)
    session.close()

    with serve(data_dir) as c:
        restored = c.app.state.sessions.get(session.id)  # type: ignore[attr-defined]
        assert restored is not None and restored.wait_rebuilt(60)
        after = history(c, session.id)
        assert after["live"] is True and after["steps"] == before["steps"]
        # Rebuilt from the log: the same figures, and what the rebuild cannot know (the
        # scans per second of the live run) from the saved history.
        for name in (*FIGURES, "truth", "pose"):
            assert after[name] == before[name], name
        saved = json.loads((data_dir / "sessions" / session.id / "map" / HISTORY_FILE).read_text())
        assert saved["scans_per_s"] == before["scans_per_s"]


def test_a_session_saved_without_a_history_still_has_its_steps(data_dir: Path) -> None:
    with serve(data_dir) as c:
        session_id = create(c, max_steps=5)
        run_to_the_end(c, session_id)
    (data_dir / "sessions" / session_id / "map" / HISTORY_FILE).unlink(missing_ok=True)
    with serve(data_dir) as c:
        body = history(c, session_id)
        rows = trajectory(c, session_id)
        assert body["steps"] == list(range(5)) and body["live"] is False
        assert body["robot_time_s"] == pytest.approx([row[0] for row in rows], abs=1e-3)
        assert body["effective_sample_size"] == [None] * 5
        for pose, row in zip(body["pose"], rows, strict=True):
            assert pose == pytest.approx(row[1:], abs=1e-4)
