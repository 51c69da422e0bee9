"""EV3 sessions through the service and the real agent (in sim mode, on a thread of this
process, over TCP on 127.0.0.1): a session that stops or ends lets the agent go at once
and for good, a refused connection says why in one sentence, a session that lost its link
while running runs on when the agent is back, and teleop never floods the agent."""

from __future__ import annotations

import functools
import itertools
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.links.agent_channel import ChannelTiming
from backend.service import session_manager
from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.robot_targets import busy_text, wrong_token_text
from tests.support.agent_peers import InProcessAgent

LOOPBACK_URL = "http://127.0.0.1"
TOKEN = "release-test-token"
CONNECT_TIMEOUT_S = 3.0


class CountingAgent(InProcessAgent):
    """The real agent, counting the hellos it took (True) or refused as busy (False), and
    the commands it was handed, with their times."""

    def __init__(self, **settings: Any) -> None:
        super().__init__(TOKEN, **{"sim_speed": 50.0, **settings})
        self.attaches: list[bool] = []
        self.commands: list[tuple[str, float]] = []
        channel = self.agent.channel
        attach, on_command = channel._attach, channel._on_command

        def counted_attach(connection: Any, hello: dict[str, Any]) -> bool:
            taken = bool(attach(connection, hello))
            self.attaches.append(taken)
            return taken

        def counted_command(message: dict[str, Any]) -> None:
            self.commands.append((str(message["type"]), time.monotonic()))
            on_command(message)

        channel._attach = counted_attach  # type: ignore[method-assign]
        channel._on_command = counted_command

    @property
    def controller(self) -> object:
        return self.agent.channel._controller

    def kinds(self, *names: str) -> list[str]:
        return [kind for kind, _ in self.commands if kind in names]


@pytest.fixture
def agent() -> Iterator[CountingAgent]:
    running = CountingAgent()
    yield running
    running.close()


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = ServiceSettings(ev3_connect_timeout_s=CONNECT_TIMEOUT_S)
    app = create_app(tmp_path / "data", tmp_path / "none", settings=settings)
    with TestClient(app, base_url=LOOPBACK_URL) as c:
        yield c


def create(client: TestClient, port: int, **body: Any) -> str:
    reply = client.post(
        "/api/sessions",
        json={
            "source": "ev3",
            "host": "127.0.0.1",
            "port": port,
            "token": TOKEN,
            "policy": "teleop",
            "particles": 10,
            **body,
        },
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def control(client: TestClient, session_id: str, action: str, **body: Any) -> dict[str, Any]:
    reply = client.post(f"/api/sessions/{session_id}/control", json={"action": action, **body})
    assert reply.status_code == 200, reply.text
    data: dict[str, Any] = reply.json()
    return data


def info(client: TestClient, session_id: str) -> dict[str, Any]:
    data: dict[str, Any] = client.get(f"/api/sessions/{session_id}").json()
    return data


def wait_for(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


# --- letting the agent go ---------------------------------------------------------------------


def test_stop_lets_the_agent_go_for_good_and_a_new_session_connects_first_time(
    client: TestClient,
) -> None:
    # The agent closes a controller idle for 0.3 s; a live session's link reconnects then
    # (the same client takes its place again), a stopped one's must not.
    agent = CountingAgent(idle_timeout_s=0.3)
    try:
        first = create(client, agent.port)
        control(client, first, "step")
        assert agent.attaches[0] is True and agent.controller is not None
        stopped_at = time.monotonic()
        assert control(client, first, "stop")["state"] == "finished"
        wait_for(lambda: agent.controller is None, timeout_s=0.5)  # freed at once
        assert time.monotonic() - stopped_at < 1.0
        hellos = len(agent.attaches)
        time.sleep(1.0)  # a link that reconnected in the background would be back by now
        assert len(agent.attaches) == hellos and agent.controller is None
        robot = client.get(f"/api/sessions/{first}/robot").json()
        assert robot["connected"] is False and robot["last_error"] is None
        assert info(client, first)["stats"]["link_connected"] is False

        second = create(client, agent.port)
        wait_for(lambda: len(agent.attaches) > hellos)  # noted after the welcome went out
        assert agent.attaches[hellos:] == [True]  # its first hello is taken: no busy, no retry
        assert control(client, second, "step")["steps"] == 1
        assert client.delete(f"/api/sessions/{second}").status_code == 204
        wait_for(lambda: agent.controller is None, timeout_s=0.5)  # and so does a delete
        hellos = len(agent.attaches)
        create(client, agent.port)
        wait_for(lambda: len(agent.attaches) > hellos)
        assert agent.attaches[hellos:] == [True]
    finally:
        agent.close()


def test_a_session_that_finishes_by_itself_lets_the_agent_go(
    client: TestClient, agent: CountingAgent
) -> None:
    session_id = create(client, agent.port, max_steps=2)
    control(client, session_id, "step")
    assert control(client, session_id, "step")["state"] == "finished"  # the step limit
    wait_for(lambda: agent.controller is None, timeout_s=0.5)
    create(client, agent.port)
    wait_for(lambda: len(agent.attaches) == 2)
    assert agent.attaches == [True, True]


# --- what a refused connection says -------------------------------------------------------------


def test_a_busy_agent_names_the_session_that_holds_it_at_once(
    client: TestClient, agent: CountingAgent
) -> None:
    holder = create(client, agent.port)
    started = time.monotonic()
    reply = client.post(
        "/api/sessions",
        json={"source": "ev3", "host": "127.0.0.1", "port": agent.port, "token": TOKEN},
    )
    assert reply.status_code == 502
    assert reply.json()["detail"] == busy_text("127.0.0.1", agent.port, holder)
    assert time.monotonic() - started < CONNECT_TIMEOUT_S / 2  # not tried for the whole timeout
    wait_for(lambda: len(agent.attaches) == 2)  # the agent notes it after it answered
    assert agent.attaches == [True, False]  # one hello, refused as busy
    control(client, holder, "stop")
    create(client, agent.port)  # now it is free


def test_a_wrong_token_is_answered_in_one_sentence(
    client: TestClient, agent: CountingAgent
) -> None:
    reply = client.post(
        "/api/sessions",
        json={"source": "ev3", "host": "127.0.0.1", "port": agent.port, "token": "not-the-token"},
    )
    assert reply.status_code == 502
    assert reply.json()["detail"] == wrong_token_text("127.0.0.1", agent.port, 0.5)


# --- auto-resume --------------------------------------------------------------------------------


@pytest.fixture
def short_reconnect(monkeypatch: pytest.MonkeyPatch) -> None:
    """A request gives up on a dropped line after 0.5 s (10 s in production), so that an
    agent away for a second makes the session disconnected."""
    timing = functools.partial(ChannelTiming, reconnect_timeout_s=0.5)
    monkeypatch.setattr(session_manager, "ChannelTiming", timing)


@pytest.mark.usefixtures("short_reconnect")
@pytest.mark.parametrize("auto_resume", [True, False])
def test_a_session_runs_on_when_the_agent_comes_back(client: TestClient, auto_resume: bool) -> None:
    agent = CountingAgent()
    port = agent.port
    try:
        session_id = create(client, port, policy="explore", autostart=True, auto_resume=auto_resume)
        assert info(client, session_id)["settings"]["auto_resume"] is auto_resume
        wait_for(lambda: info(client, session_id)["steps"] >= 2)
        agent.close()  # killed mid-run
        wait_for(lambda: info(client, session_id)["state"] == "disconnected")
        error = info(client, session_id)["error"]
        assert error.startswith("the link to the EV3 was lost (")
        then = "the session runs on by itself" if auto_resume else "Start carries on"
        assert error.endswith(f"; {then} once it is back")
        time.sleep(0.5)
        agent = CountingAgent(port=port)  # back on the same port
        wait_for(lambda: info(client, session_id)["stats"]["link_connected"] is True)
        if not auto_resume:
            time.sleep(0.5)
            assert info(client, session_id)["state"] == "disconnected"
            control(client, session_id, "start")
        wait_for(lambda: info(client, session_id)["state"] == "running")
        assert info(client, session_id)["error"] is None
        steps = info(client, session_id)["steps"]
        wait_for(lambda: info(client, session_id)["steps"] > steps)  # it really runs on
        control(client, session_id, "stop")
    finally:
        agent.close()


# --- teleop -------------------------------------------------------------------------------------


def test_holding_a_key_drives_one_command_at_a_time_and_stop_ends_it(
    client: TestClient,
) -> None:
    agent = CountingAgent(sim_speed=10.0)  # a command (move, then scan) takes a moment
    try:
        session_id = create(client, agent.port)
        control(client, session_id, "start")
        wait_for(lambda: info(client, session_id)["steps"] == 1)
        presses = 0
        started = time.monotonic()
        while time.monotonic() - started < 2.0:  # the dashboard repeats the key while held
            stats = control(client, session_id, "teleop", command="w")["stats"]["teleop"]
            assert stats["pending"] in ("forward", None)
            presses += 1
            time.sleep(0.05)
        stats = control(client, session_id, "teleop", command="stop")["stats"]["teleop"]
        released = time.monotonic()
        assert stats["pending"] is None
        wait_for(lambda: info(client, session_id)["stats"]["teleop"]["playing"] is None)
        # A move begun just before the stop may reach the agent a moment later (and is cut
        # short); none may come after that.
        moves_after_release = [
            t for kind, t in agent.commands if kind == "move" and t > released + 0.2
        ]
        time.sleep(0.3)
        control(client, session_id, "stop")
    finally:
        agent.close()

    moves = agent.kinds("move")
    assert 2 <= len(moves) < presses / 3  # it drove, but far fewer commands than presses
    # One motion command at a time: every move is followed by the scan that maps it.
    motion = agent.kinds("move", "scan")
    assert ("move", "move") not in itertools.pairwise(motion)
    assert moves_after_release == []  # nothing was left to drive after the release
