"""An EV3 session through the service: the agent in sim mode as a real process on 127.0.0.1."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.service.app import create_app
from backend.service.frames import decode_frame

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "service-test-token"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def agent_port(tmp_path: Path) -> Iterator[int]:
    port = free_port()
    log = (tmp_path / "agent.log").open("wb")
    process = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / "ev3_agent" / "ev3_agent.py"),
            "--hardware",
            "sim",
            "--world",
            str(ROOT / "sim_worlds" / "arena.yaml"),
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--token",
            TOKEN,
            "--sim-speed",
            "200",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )
    try:
        deadline = time.monotonic() + 30
        while True:
            assert process.poll() is None, (tmp_path / "agent.log").read_text()
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the agent did not start"
                time.sleep(0.1)
        yield port
    finally:
        process.terminate()
        process.wait(timeout=10)
        log.close()


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(tmp_path / "data", tmp_path / "none"), base_url=LOOPBACK_URL) as c:
        yield c


def test_an_ev3_session_drives_maps_and_reports_the_robot(
    client: TestClient, agent_port: int, tmp_path: Path
) -> None:
    body = {"source": "ev3", "host": "127.0.0.1", "port": agent_port, "token": TOKEN}
    reply = client.post("/api/sessions", json={**body, "policy": "teleop", "particles": 20})
    assert reply.status_code == 201, reply.text
    session_id = reply.json()["id"]
    info = client.get(f"/api/sessions/{session_id}").json()
    assert info["settings"]["source"] == "ev3" and info["settings"]["ev3_port"] == agent_port
    assert TOKEN not in str(info)
    assert TOKEN.encode() not in (tmp_path / "data" / "ev3slam.sqlite3").read_bytes()

    robot = client.get(f"/api/sessions/{session_id}/robot").json()
    assert robot["connected"] is True and robot["hardware"]

    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        assert decode_frame(ws.receive_bytes()).type == "snapshot"
        ws.send_json({"type": "control", "action": "step"})
        for command in ("forward", "forward"):
            ws.send_json({"type": "teleop", "command": command})
            ws.send_json({"type": "control", "action": "step"})
        frame = None
        for _ in range(100):
            frame = decode_frame(ws.receive_bytes())
            if frame.type == "update" and frame.meta["stats"]["steps"] == 3:
                break
        assert frame is not None and frame.meta["stats"]["link_connected"] is True
    client.post(f"/api/sessions/{session_id}/control", json={"action": "stop"})
    info = client.get(f"/api/sessions/{session_id}").json()
    assert info["state"] == "finished" and info["steps"] == 3
    rows = client.get(f"/api/sessions/{session_id}/trajectory.csv").text.splitlines()
    assert len(rows) == 4
    # Each step scans, then plays the queued command: the last scan saw the first 5 cm move.
    assert float(rows[-1].split(",")[1]) == pytest.approx(0.05, abs=0.02)
    log = client.get(f"/api/sessions/{session_id}/log.jsonl").text
    assert '"source": "ev3"' in log.splitlines()[0]
    assert client.delete(f"/api/sessions/{session_id}").status_code == 204


def test_an_ev3_session_can_explore(client: TestClient, agent_port: int) -> None:
    body = {"source": "ev3", "host": "127.0.0.1", "port": agent_port, "token": TOKEN}
    reply = client.post("/api/sessions", json={**body, "policy": "explore", "particles": 20})
    assert reply.status_code == 201, reply.text
    session_id = reply.json()["id"]
    for _ in range(3):
        info = client.post(f"/api/sessions/{session_id}/control", json={"action": "step"}).json()
    assert info["settings"]["policy"] == "explore" and info["steps"] == 3
    client.post(f"/api/sessions/{session_id}/control", json={"action": "stop"})
    info = client.get(f"/api/sessions/{session_id}").json()
    assert (info["state"], info["finish_reason"]) == ("finished", "stopped")
    rows = client.get(f"/api/sessions/{session_id}/trajectory.csv").text.splitlines()
    (x0, y0), (x, y) = ((float(v) for v in row.split(",")[1:3]) for row in (rows[1], rows[-1]))
    assert math.hypot(x - x0, y - y0) > 0.05  # it drove off towards a frontier
    assert client.delete(f"/api/sessions/{session_id}").status_code == 204


def test_an_ev3_session_goes_to_a_goal(client: TestClient, agent_port: int) -> None:
    body = {"source": "ev3", "host": "127.0.0.1", "port": agent_port, "token": TOKEN}
    reply = client.post("/api/sessions", json={**body, "policy": "teleop", "particles": 20})
    session_id = reply.json()["id"]
    url = f"/api/sessions/{session_id}/control"
    client.post(url, json={"action": "step"})
    # The map frame of a robot starts where it stands, facing +x: 30 cm ahead, 10 cm left.
    goal = (0.3, 0.1)
    reply = client.post(url, json={"action": "go_to", "x": goal[0], "y": goal[1]})
    assert reply.status_code == 200, reply.text
    assert reply.json()["state"] == "running"  # the goal started the paused session
    report: dict[str, object] = {}
    for _ in range(600):
        report = client.get(f"/api/sessions/{session_id}").json()["stats"]["goal"]
        if report["status"] != "driving":
            break
        time.sleep(0.05)
    assert report["status"] == "arrived", report
    client.post(url, json={"action": "stop"})
    rows = client.get(f"/api/sessions/{session_id}/trajectory.csv").text.splitlines()
    x, y = (float(v) for v in rows[-1].split(",")[1:3])
    assert math.hypot(x - goal[0], y - goal[1]) <= 0.05
    assert client.delete(f"/api/sessions/{session_id}").status_code == 204


def test_wrong_token_and_no_agent_are_502(client: TestClient, agent_port: int) -> None:
    body = {"source": "ev3", "host": "127.0.0.1", "policy": "teleop", "particles": 10}
    reply = client.post("/api/sessions", json={**body, "port": agent_port, "token": "wrong"})
    assert reply.status_code == 502 and "refused" in reply.json()["detail"]
    reply = client.post("/api/sessions", json={**body, "port": free_port(), "token": TOKEN})
    assert reply.status_code == 502 and "cannot reach" in reply.json()["detail"]
    reply = client.post("/api/sessions", json={**body, "port": agent_port})
    assert reply.status_code == 422 and "token" in reply.json()["detail"]
    assert client.get("/api/sessions").json() == []


def test_robot_status_needs_an_ev3_session(client: TestClient) -> None:
    session_id = client.post("/api/sessions", json={"world_id": "arena", "particles": 10}).json()[
        "id"
    ]
    assert client.get(f"/api/sessions/{session_id}/robot").status_code == 409
    assert client.get(f"/api/sessions/{'0' * 32}/robot").status_code == 404
