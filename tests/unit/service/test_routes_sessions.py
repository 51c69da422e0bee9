import io
import json
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from backend.export.map_files import FILE_NAMES
from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.routes_sessions import DOWNLOADS, SessionOut, panel_reason
from backend.service.session_state import FinishReason, SessionState
from backend.service.storage import SessionRecord

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only

SETTINGS = ServiceSettings(max_running_sessions=2, max_particles=50, max_steps=500)


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    app = create_app(tmp_path / "data", frontend_dist=tmp_path / "none", settings=SETTINGS)
    with TestClient(app, base_url=LOOPBACK_URL) as c:
        yield c


def create(client: TestClient, **body: object) -> str:
    reply = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 10, "max_steps": 5, **body}
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def wait_for(client: TestClient, session_id: str, state: str) -> dict:
    for _ in range(1000):
        info = client.get(f"/api/sessions/{session_id}").json()
        if info["state"] == state:
            return info
        time.sleep(0.01)
    raise AssertionError(f"session never reached {state}: {info}")


def control(client: TestClient, session_id: str, action: str, **extra: object):  # type: ignore[no-untyped-def]
    return client.post(f"/api/sessions/{session_id}/control", json={"action": action, **extra})


def test_create_list_get_and_delete(client: TestClient) -> None:
    session_id = create(client, seed=7)
    info = client.get(f"/api/sessions/{session_id}").json()
    assert info["state"] == "created" and info["steps"] == 0 and info["live"] is True
    assert info["settings"]["particles"] == 10 and info["settings"]["seed"] == 7
    assert info["settings"]["rectilinear_walls"] is True  # the IR default
    assert info["websocket_url"] == f"/ws/sessions/{session_id}"
    assert [s["id"] for s in client.get("/api/sessions").json()] == [session_id]
    assert client.delete(f"/api/sessions/{session_id}").status_code == 204
    assert client.get(f"/api/sessions/{session_id}").status_code == 404
    assert client.get("/api/sessions").json() == []


def test_the_right_angle_prior_follows_the_request_or_the_sensor(client: TestClient) -> None:
    slanted = create(client, rectilinear_walls=False)
    assert client.get(f"/api/sessions/{slanted}").json()["settings"]["rectilinear_walls"] is False
    lidar = create(client, sensor="lidar")
    assert client.get(f"/api/sessions/{lidar}").json()["settings"]["rectilinear_walls"] is False
    squared = create(client, sensor="lidar", rectilinear_walls=True)
    assert client.get(f"/api/sessions/{squared}").json()["settings"]["rectilinear_walls"] is True


def test_run_to_the_step_limit(client: TestClient) -> None:
    session_id = create(client)
    reply = control(client, session_id, "start")
    assert reply.status_code == 200 and reply.json()["state"] in ("running", "finished")
    info = wait_for(client, session_id, "finished")
    assert info["steps"] == 5
    assert info["finish_reason"] == "step limit"
    stats = info["stats"]
    assert stats["steps"] == 5
    assert stats["finish_reason"] == "step limit"
    assert stats["scans_per_s"] > 0
    assert 0 < stats["effective_sample_size"] <= 10
    assert 0.0 <= stats["right_angle_confidence"] <= 1.0  # the arena's walls are square
    assert stats["position_error_m"] >= 0


def test_pause_step_stop_reset(client: TestClient) -> None:
    session_id = create(client, max_steps=500, speed=0.001)  # slow: one step at a time
    assert control(client, session_id, "step").json()["steps"] == 1
    assert control(client, session_id, "step").json()["state"] == "paused"
    assert control(client, session_id, "start").json()["state"] == "running"
    assert control(client, session_id, "pause").json()["state"] == "paused"
    assert control(client, session_id, "speed", speed=0).json()["settings"]["speed"] == 0
    info = control(client, session_id, "stop").json()
    assert (info["state"], info["finish_reason"]) == ("finished", "stopped")
    assert info["stats"]["finish_reason"] == "stopped"
    reply = control(client, session_id, "start")
    assert reply.status_code == 409 and "reset" in reply.json()["detail"]
    info = control(client, session_id, "reset").json()
    assert (info["state"], info["steps"], info["finish_reason"]) == ("created", 0, None)
    assert info["stats"]["finish_reason"] is None


def test_a_simulated_session_explores_by_default_and_finishes_by_itself(
    client: TestClient, tmp_path: Path
) -> None:
    session_id = create(client, max_steps=300)
    assert client.get(f"/api/sessions/{session_id}").json()["settings"]["policy"] == "explore"
    control(client, session_id, "start")
    info = wait_for(client, session_id, "finished")
    assert info["finish_reason"] == "explored" and info["error"] is None
    assert info["stats"]["finish_reason"] == "explored"
    assert 0 < info["steps"] < 300  # no reachable frontier left, long before the limit
    stats_file = tmp_path / "data" / "sessions" / session_id / "map" / "stats.json"
    assert json.loads(stats_file.read_text())["finish_reason"] == "explored"


def test_teleop_through_rest(client: TestClient) -> None:
    session_id = create(client, policy="teleop", max_steps=50)
    control(client, session_id, "step")
    assert control(client, session_id, "teleop", command="forward").status_code == 200
    control(client, session_id, "step")
    reply = control(client, session_id, "teleop", command="fly")
    assert reply.status_code == 422 and "unknown teleop command" in reply.json()["detail"]
    other = create(client)
    assert control(client, other, "teleop", command="forward").status_code == 409


def test_more_running_sessions_than_the_limit_is_429(client: TestClient) -> None:
    ids = [create(client, max_steps=500, speed=0.001) for _ in range(3)]
    assert control(client, ids[0], "start").status_code == 200
    assert control(client, ids[1], "start").status_code == 200
    reply = control(client, ids[2], "start")
    assert reply.status_code == 429 and "limit" in reply.json()["detail"]
    reply = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 10, "autostart": True}
    )
    assert reply.status_code == 429
    control(client, ids[0], "pause")
    assert control(client, ids[2], "start").status_code == 200


@pytest.mark.parametrize(
    ("body", "status", "words"),
    [
        ({"world_id": "arena", "particles": 51}, 422, "particles"),
        ({"world_id": "arena", "particles": 0}, 422, "particles"),
        ({"world_id": "arena", "max_steps": 501}, 422, "max_steps"),
        ({"world_id": "arena", "speed": -1}, 422, "speed"),
        ({"world_id": "arena", "policy": "dance"}, 422, "policy"),
        ({"world_id": "nowhere"}, 404, "world"),
        ({"log_id": "f" * 32}, 404, "log"),
        ({"log_id": "../../etc/passwd"}, 404, "log"),
        ({}, 422, "world_id"),
        ({"world_id": "arena", "log_id": "x"}, 422, "not both"),
        ({"world_id": "arena", "particles": "many"}, 422, "particles"),
    ],
)
def test_bad_sessions_are_refused(client: TestClient, body: dict, status: int, words: str) -> None:
    reply = client.post("/api/sessions", json={"particles": 10, "max_steps": 5, **body})
    assert reply.status_code == status, reply.text
    assert words in reply.json()["detail"]
    assert client.get("/api/sessions").json() == []


def test_unknown_ids_and_actions(client: TestClient) -> None:
    missing = "0" * 32
    assert client.get(f"/api/sessions/{missing}").status_code == 404
    assert control(client, missing, "start").status_code == 404
    assert client.delete(f"/api/sessions/{missing}").status_code == 404
    assert client.get(f"/api/sessions/{missing}/map.pgm").status_code == 404
    session_id = create(client)
    assert control(client, session_id, "dance").status_code == 422
    assert client.get(f"/api/sessions/{session_id}/secret.txt").status_code == 404
    reply = client.get(f"/api/sessions/{session_id}/map.pgm")
    assert reply.status_code == 404 and "not there yet" in reply.json()["detail"]


def test_downloads_parse(client: TestClient) -> None:
    session_id = create(client, max_steps=8)
    control(client, session_id, "start")
    wait_for(client, session_id, "finished")
    files = {}
    for name in DOWNLOADS:
        reply = client.get(f"/api/sessions/{session_id}/{name}")
        assert reply.status_code == 200, name
        files[name] = reply.content

    pgm = files["map.pgm"]
    header = [line for line in pgm.split(b"\n")[:5] if not line.startswith(b"#")]
    magic, size, maxval = header[:3]
    cols, rows = (int(v) for v in size.split())
    assert magic == b"P5" and maxval == b"255"
    cells = np.frombuffer(pgm[-rows * cols :], dtype=np.uint8)
    assert set(np.unique(cells)) <= {0, 205, 254} and (cells == 0).any() and (cells == 254).any()

    doc = yaml.safe_load(files["map.yaml"])
    assert set(doc) >= {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"}
    assert doc["image"] == "map.pgm" and doc["negate"] == 0

    lines = files["trajectory.csv"].decode().splitlines()
    assert lines[0] == "t,x,y,theta" and len(lines) == 9
    # A simulated session maps in the world frame: the trajectory starts at the start pose.
    start = client.get("/api/worlds/arena").json()["start"]
    assert [float(v) for v in lines[1].split(",")][1:] == pytest.approx(start, abs=1e-6)

    grid = np.load(io.BytesIO(files["map.npy"]), allow_pickle=False)
    assert grid.shape == (rows, cols)
    assert set(np.unique(grid)) <= {-1, 0, 100}
    assert files["map.png"].startswith(b"\x89PNG")

    log = files["log.jsonl"].decode().splitlines()
    assert '"type": "header"' in log[0] and len(log) == 9

    archive = zipfile.ZipFile(io.BytesIO(files["map.zip"]))
    names = set(archive.namelist())
    assert names == set(FILE_NAMES)
    assert archive.read("map.pgm") == pgm


def test_replay_an_uploaded_log(client: TestClient) -> None:
    recorded = create(client, max_steps=6)
    control(client, recorded, "start")
    wait_for(client, recorded, "finished")
    log = client.get(f"/api/sessions/{recorded}/log.jsonl").content
    reply = client.post("/api/logs", files={"log": ("../run.jsonl", log, "application/jsonl")})
    assert reply.status_code == 201, reply.text
    replay = create(client, world_id=None, log_id=reply.json()["id"], max_steps=100)
    control(client, replay, "start")
    info = wait_for(client, replay, "finished")
    assert info["steps"] == 6 and info["settings"]["policy"] is None
    assert info["world_id"] == "arena"  # a simulator log reports the world it was made in
    assert (
        client.get(f"/api/sessions/{replay}/map.pgm").content
        == client.get(f"/api/sessions/{recorded}/map.pgm").content
    )


def test_bad_log_uploads(client: TestClient) -> None:
    reply = client.post("/api/logs", files={"log": ("x.log", b"hello world\n", "text/plain")})
    assert reply.status_code == 422 and "line 1" in reply.json()["detail"]
    reply = client.post("/api/logs", files={"log": ("x.log", b"", "text/plain")})
    assert reply.status_code == 422
    for junk in (bytes(range(256)) * 4, b"\x1f\x8b" + b"\x00" * 50, b'{"type": "header"}\n'):
        reply = client.post("/api/logs", files={"log": ("x.log", junk, "text/plain")})
        assert reply.status_code == 422, junk[:20]
        assert isinstance(reply.json()["detail"], str)


def test_a_log_broken_after_its_first_steps_is_refused_at_the_upload(client: TestClient) -> None:
    recorded = create(client, max_steps=4)
    control(client, recorded, "start")
    wait_for(client, recorded, "finished")
    lines = client.get(f"/api/sessions/{recorded}/log.jsonl").content.splitlines()
    broken = b"\n".join([*lines[:3], b'{"type": "step", "t": "soon"}', *lines[3:]]) + b"\n"
    logs_before = len(list((client.app.state.data_dir / "logs").glob("*")))  # type: ignore[attr-defined]
    reply = client.post("/api/logs", files={"log": ("run.jsonl", broken, "application/jsonl")})
    assert reply.status_code == 422
    assert "line 4" in reply.json()["detail"]
    assert len(list((client.app.state.data_dir / "logs").glob("*"))) == logs_before  # type: ignore[attr-defined]


def test_restart_lists_sessions_and_brings_a_created_one_back_created(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with TestClient(create_app(data, settings=SETTINGS), base_url=LOOPBACK_URL) as c:
        done = create(c, max_steps=4)
        control(c, done, "start")
        wait_for(c, done, "finished")
        pgm = c.get(f"/api/sessions/{done}/map.pgm").content
        idle = create(c)
    with TestClient(create_app(data, settings=SETTINGS), base_url=LOOPBACK_URL) as c:
        listed = {s["id"]: s for s in c.get("/api/sessions").json()}
        assert listed[done]["state"] == "finished" and listed[done]["live"] is False
        assert listed[idle]["state"] == "created" and listed[idle]["live"] is True
        assert c.get(f"/api/sessions/{done}/map.pgm").content == pgm
        assert control(c, done, "start").status_code == 409
        assert c.delete(f"/api/sessions/{done}").status_code == 204


def test_openapi_documents_the_contract(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for path in (
        "/api/health",
        "/api/worlds",
        "/api/worlds/{world_id}",
        "/api/worlds/{world_id}/image",
        "/api/sessions",
        "/api/sessions/{session_id}",
        "/api/sessions/{session_id}/control",
        "/api/sessions/{session_id}/thumbnail.png",
        "/api/sessions/{session_id}/{file_name}",
        "/api/logs",
    ):
        assert path in spec["paths"], path
    assert "SessionIn" in spec["components"]["schemas"]
    assert client.get("/docs").status_code == 200


def test_a_session_row_says_what_the_sessions_panel_shows(client: TestClient) -> None:
    recorded = create(client, max_steps=4)
    info = client.get(f"/api/sessions/{recorded}").json()
    assert (info["source"], info["viewers"], info["reason"]) == ("sim", 0, None)
    assert info["thumbnail_url"].startswith(f"/api/sessions/{recorded}/thumbnail.png?v=")
    before = info["thumbnail_url"]
    control(client, recorded, "start")
    info = wait_for(client, recorded, "finished")
    assert info["reason"] == info["finish_reason"] == "step limit"
    assert info["thumbnail_url"] != before  # the picture has changed: so has its address
    assert client.get(info["thumbnail_url"]).status_code == 200
    log = client.get(f"/api/sessions/{recorded}/log.jsonl").content
    log_id = client.post("/api/logs", files={"log": ("run.jsonl", log)}).json()["id"]
    replay = create(client, world_id=None, log_id=log_id, max_steps=100)
    assert client.get(f"/api/sessions/{replay}").json()["source"] == "log"
    control(client, replay, "start")
    info = wait_for(client, replay, "finished")
    assert info["finish_reason"] == info["stats"]["finish_reason"] == "end of log"
    assert info["reason"] == "end of log" and info["error"] is None
    listed = {s["id"]: s for s in client.get("/api/sessions").json()}
    assert listed[replay]["reason"] == "end of log" and listed[recorded]["viewers"] == 0


@pytest.mark.parametrize(
    ("state", "finish_reason", "error", "reason"),
    [
        ("created", None, None, None),
        ("running", None, None, None),
        ("paused", None, None, None),
        (
            "paused",
            None,
            "paused: nobody watched it for 10 min",
            "paused: nobody watched it for 10 min",
        ),
        ("finished", "explored", None, "explored"),
        (
            "finished",
            None,
            "finished before reasons were kept",
            "finished before reasons were kept",
        ),
        ("disconnected", None, "the EV3 stopped answering", "the EV3 stopped answering"),
        ("failed", None, "RuntimeError: boom", "RuntimeError: boom"),
    ],
)
def test_the_panel_reason_is_one_line_for_each_state(
    state: str, finish_reason: str | None, error: str | None, reason: str | None
) -> None:
    record = SessionRecord(
        id="0" * 32,
        world_id="arena",
        log_id=None,
        settings={},
        state=SessionState(state),
        steps=3,
        stats={},
        error=error,
        snapshot_at=None,
        created=1.0,
        updated=2.0,
        finish_reason=FinishReason(finish_reason) if finish_reason else None,
    )
    assert panel_reason(record) == reason
    assert SessionOut.of(record, None).source == "sim"  # a record from before sources: sim


def test_deleting_the_finished_sessions_keeps_the_others(client: TestClient) -> None:
    data_dir: Path = client.app.state.data_dir  # type: ignore[attr-defined]
    finished = [create(client, max_steps=3), create(client, max_steps=3)]
    for session_id in finished:
        control(client, session_id, "start")
        wait_for(client, session_id, "finished")
    running = create(client, max_steps=500, speed=0.001)  # slow: it runs on meanwhile
    assert control(client, running, "start").json()["state"] == "running"
    created = create(client)
    reply = client.delete("/api/sessions", params={"state": "finished"})
    assert reply.status_code == 200
    assert reply.json() == {"deleted": finished}  # oldest first
    for session_id in finished:
        assert client.get(f"/api/sessions/{session_id}").status_code == 404
        assert not (data_dir / "sessions" / session_id).exists()
    assert [s["id"] for s in client.get("/api/sessions").json()] == [running, created]
    assert client.get(f"/api/sessions/{running}").json()["state"] == "running"
    assert (data_dir / "sessions" / running / "log.jsonl").is_file()
    assert client.delete("/api/sessions?state=failed").json() == {"deleted": []}
    assert client.delete("/api/sessions?state=finished").json() == {"deleted": []}


@pytest.mark.parametrize("query", ["", "?state=running", "?state=paused", "?state=everything"])
def test_deleting_in_bulk_needs_finished_or_failed(client: TestClient, query: str) -> None:
    session_id = create(client)
    reply = client.delete(f"/api/sessions{query}")
    assert reply.status_code == 422
    detail = reply.json()["detail"]
    assert "state=finished or state=failed" in detail and "never deleted" in detail
    assert client.get(f"/api/sessions/{session_id}").status_code == 200
