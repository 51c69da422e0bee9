"""A session's viewers and the idle pause: a running session that no WebSocket viewer watches
for ``idle_pause_s`` pauses by itself, saying so, and a pause stops an EV3's motors."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.frames import decode_frame
from tests.support.agent_peers import InProcessAgent

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only
IDLE_S = 0.3
TOKEN = "viewers-test-token"

MakeClient = Callable[[float], AbstractContextManager[TestClient]]


@pytest.fixture
def make_client(tmp_path: Path) -> MakeClient:
    """A client of a server whose sessions pause after ``idle_pause_s`` without a viewer."""

    @contextmanager
    def make(idle_pause_s: float) -> Iterator[TestClient]:
        settings = ServiceSettings(idle_pause_s=idle_pause_s, max_frames_per_s=200)
        app = create_app(tmp_path / "data", tmp_path / "none", settings=settings)
        with TestClient(app, base_url=LOOPBACK_URL) as client:
            yield client

    return make


@pytest.fixture
def client(make_client: MakeClient) -> Iterator[TestClient]:
    with make_client(IDLE_S) as c:
        yield c


def create(client: TestClient, **body: object) -> str:
    """A teleop session: once started it runs, waiting for commands, until it is paused."""
    reply = client.post(
        "/api/sessions",
        json={"world_id": "arena", "particles": 10, "max_steps": 500, "policy": "teleop", **body},
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def info(client: TestClient, session_id: str) -> dict[str, Any]:
    reply = client.get(f"/api/sessions/{session_id}")
    assert reply.status_code == 200, reply.text
    data: dict[str, Any] = reply.json()
    return data


def wait_until(
    client: TestClient, session_id: str, accept: Callable[[dict[str, Any]], bool], timeout_s: float
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        data = info(client, session_id)
        if accept(data):
            return data
        assert time.monotonic() < deadline, f"the session never got there: {data}"
        time.sleep(0.01)


def control(client: TestClient, session_id: str, action: str) -> dict[str, Any]:
    reply = client.post(f"/api/sessions/{session_id}/control", json={"action": action})
    assert reply.status_code == 200, reply.text
    data: dict[str, Any] = reply.json()
    return data


def test_a_running_session_that_nobody_watches_pauses_by_itself(client: TestClient) -> None:
    started = time.monotonic()
    session_id = create(client, autostart=True)  # never watched: counted from its start
    assert info(client, session_id)["state"] == "running"
    paused = wait_until(client, session_id, lambda d: d["state"] == "paused", timeout_s=3.0)
    assert time.monotonic() - started >= IDLE_S
    assert paused["reason"] == paused["error"] == "paused: nobody watched it for 0.3 s"
    assert paused["viewers"] == 0
    # Start carries on, the note gone; unwatched, it pauses again.
    running = control(client, session_id, "start")
    assert (running["state"], running["reason"], running["error"]) == ("running", None, None)
    again = time.monotonic()
    wait_until(client, session_id, lambda d: d["state"] == "paused", timeout_s=3.0)
    assert time.monotonic() - again >= IDLE_S * 0.9
    # A pause by hand says nothing.
    control(client, session_id, "start")
    assert control(client, session_id, "pause")["reason"] is None


def test_a_watched_session_runs_on_and_pauses_once_its_last_viewer_has_left(
    client: TestClient,
) -> None:
    session_id = create(client)
    path = f"ws://127.0.0.1/ws/sessions/{session_id}"
    with client.websocket_connect(path) as first:
        assert decode_frame(first.receive_bytes()).meta["type"] == "snapshot"
        assert info(client, session_id)["viewers"] == 1
        control(client, session_id, "start")
        with client.websocket_connect(path) as second:
            decode_frame(second.receive_bytes())
            assert info(client, session_id)["viewers"] == 2
        time.sleep(3 * IDLE_S)  # one viewer still watches
        data = info(client, session_id)
        assert (data["state"], data["viewers"], data["reason"]) == ("running", 1, None)
    left = time.monotonic()
    paused = wait_until(client, session_id, lambda d: d["state"] == "paused", timeout_s=3.0)
    assert time.monotonic() - left >= IDLE_S * 0.9  # counted from when the last one left
    assert paused["viewers"] == 0 and "nobody watched it" in paused["reason"]


def test_a_viewer_who_attaches_stops_the_countdown(make_client: MakeClient) -> None:
    with make_client(1.0) as client:
        session_id = create(client, autostart=True)
        time.sleep(0.2)
        with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
            decode_frame(ws.receive_bytes())
            time.sleep(1.5)  # past the idle time counted from the start
            assert info(client, session_id)["state"] == "running"


def test_an_idle_pause_of_zero_never_pauses(make_client: MakeClient) -> None:
    with make_client(0.0) as client:
        session_id = create(client, autostart=True)
        time.sleep(3 * IDLE_S)
        assert info(client, session_id)["state"] == "running"


def test_the_idle_pause_is_a_number_of_seconds_not_below_zero() -> None:
    assert ServiceSettings().idle_pause_s == 600.0  # ten minutes by default
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="idle-pause-s"):
            ServiceSettings(idle_pause_s=bad)


# --- an EV3: the pause stops its motors ------------------------------------------------------


@pytest.fixture
def agent() -> Iterator[InProcessAgent]:
    """The real agent on simulated hardware (fast), on a thread of this process; requested
    before the client, so that it outlives the server's shutdown."""
    running = InProcessAgent(TOKEN, sim_speed=200.0)
    yield running
    running.close()


def create_ev3(client: TestClient, agent: InProcessAgent, **body: object) -> str:
    reply = client.post(
        "/api/sessions",
        json={
            "source": "ev3",
            "host": "127.0.0.1",
            "port": agent.port,
            "token": TOKEN,
            "policy": "teleop",
            "particles": 10,
            **body,
        },
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def test_pausing_an_ev3_session_stops_its_motors(
    agent: InProcessAgent, make_client: MakeClient
) -> None:
    with make_client(0.0) as client:
        session_id = create_ev3(client, agent)
        control(client, session_id, "start")
        # The first scan taken, it waits for teleop commands: nothing moves, nothing stops.
        wait_until(client, session_id, lambda d: d["steps"] >= 1, timeout_s=10.0)
        stops = len(agent.hardware.stop_times_s)
        assert control(client, session_id, "pause")["state"] == "paused"
        assert len(agent.hardware.stop_times_s) > stops  # by the time the pause answers
        assert info(client, session_id)["source"] == "ev3"


def test_an_ev3_session_that_nobody_watches_pauses_and_stops_its_motors(
    agent: InProcessAgent, make_client: MakeClient
) -> None:
    with make_client(1.0) as client:
        session_id = create_ev3(client, agent, autostart=True)
        wait_until(client, session_id, lambda d: d["steps"] >= 1, timeout_s=10.0)
        stops = len(agent.hardware.stop_times_s)
        assert info(client, session_id)["state"] == "running"
        paused = wait_until(client, session_id, lambda d: d["state"] == "paused", timeout_s=5.0)
        assert paused["reason"] == "paused: nobody watched it for 1 s"
        assert len(agent.hardware.stop_times_s) > stops
