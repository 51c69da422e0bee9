"""The EV3 panel against ev3_agent running on the simulator (``--hardware sim``) on this machine.

Connecting creates an EV3 session on the server; the keys drive it, the panel shows the link
and the battery, disconnecting stops it. A wrong token is refused in words.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e

REPO_ROOT = Path(__file__).resolve().parents[2]
TOKEN = "e2e-secret-token"
AGENT_ARGS = ("--token", TOKEN, "--sim-speed", "50")


class Agent:
    """ev3_agent on the simulated labyrinth, on a fixed port of 127.0.0.1; it can be killed
    and started again on the same port (as a brick that reboots)."""

    def __init__(self) -> None:
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = int(probe.getsockname()[1])
        self.process: subprocess.Popen[str] | None = None

    def start(self) -> None:
        agent = REPO_ROOT / "ev3_agent" / "ev3_agent.py"
        world = REPO_ROOT / "sim_worlds" / "labyrinth.yaml"
        self.process = process = subprocess.Popen(
            [
                sys.executable,
                str(agent),
                "--hardware",
                "sim",
                "--world",
                str(world),
                *AGENT_ARGS,
                "--port",
                str(self.port),
            ],
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        deadline = time.monotonic() + 30
        assert process.stdout is not None
        while True:
            line = process.stdout.readline()
            if line.startswith("LISTENING"):
                return
            if not line and process.poll() is not None:
                pytest.fail(f"ev3_agent exited with {process.returncode} before listening")
            if time.monotonic() > deadline:
                pytest.fail("ev3_agent did not start listening within 30 s")

    def kill(self) -> None:
        if self.process is not None:
            self.process.kill()
            self.process.wait(10)
            self.process = None

    def stop(self) -> None:
        if self.process is not None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
            self.process = None


@pytest.fixture
def agent() -> Iterator[Agent]:
    running = Agent()
    running.start()
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture
def agent_port(agent: Agent) -> int:
    return agent.port


def connect(dashboard: Dashboard, port: int, token: str = TOKEN) -> None:
    page = dashboard.page
    page.get_by_test_id("ev3-host").fill("127.0.0.1")
    page.get_by_test_id("ev3-port").fill(str(port))
    page.get_by_test_id("ev3-token").fill(token)
    page.get_by_test_id("ev3-connect").click()


def test_connect_drive_and_disconnect_an_ev3(
    dashboard: Dashboard,
    agent_port: int,
    page_errors: list[str],
    screenshot: Callable[[str], Path],
) -> None:
    page = dashboard.page
    connect = page.get_by_test_id("ev3-connect")
    expect(connect).to_be_enabled()  # the server supports EV3 sessions
    dashboard.configure(policy="teleop", max_steps=500, speed="0")

    page.get_by_test_id("ev3-host").fill("127.0.0.1")
    page.fill("#ev3-port", str(agent_port))
    page.fill("#ev3-token", "not-the-token")
    connect.click()
    error = page.get_by_test_id("ev3-error")
    expect(error).to_be_visible()
    expect(error).not_to_contain_text("HTTP")
    screenshot("refused")

    page.fill("#ev3-token", TOKEN)
    connect.click()
    expect(error).to_be_hidden()
    expect(page.locator("#ev3-status")).to_contain_text("connected to 127.0.0.1")
    expect(page.get_by_test_id("connection")).to_have_attribute("data-state", "connected")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'running'")
    page.get_by_test_id("map-canvas").focus()
    page.keyboard.press("w")
    dashboard.wait_for("h.pose !== null", timeout_ms=20_000)
    start = dashboard.hook("pose")
    assert isinstance(start, list)
    for _ in range(3):
        page.keyboard.press("ArrowUp")
        page.wait_for_timeout(200)
    dashboard.wait_for(
        f"h.pose && Math.hypot(h.pose[0] - {start[0]}, h.pose[1] - {start[1]}) > 0.05",
        timeout_ms=20_000,
    )
    dashboard.wait_for("h.tileCount > 0")
    screenshot("driving")

    page.locator("#ev3-disconnect").click()
    expect(page.locator("#ev3-status")).to_contain_text("disconnected")
    dashboard.wait_for("h.state === 'finished'")
    expect(connect).to_be_enabled()
    # the browser logs the refused connection's 502 answer itself; nothing else may fail
    assert [e for e in page_errors if "502 (Bad Gateway)" not in e] == []


def test_disconnect_lets_the_robot_go_and_connect_works_first_time(
    dashboard: Dashboard, agent_port: int, page_errors: list[str]
) -> None:
    page = dashboard.page
    dashboard.configure(policy="teleop", max_steps=500, speed="0")
    connect(dashboard, agent_port)
    expect(page.locator("#ev3-status")).to_contain_text("connected to 127.0.0.1")
    first = dashboard.hook("sessionId")
    page.get_by_test_id("ev3-disconnect").click()
    dashboard.wait_for("h.state === 'finished'")
    # at once, not after a background reconnect gives up: the agent is free for a new controller
    connect(dashboard, agent_port)
    expect(page.locator("#ev3-status")).to_contain_text("connected to 127.0.0.1")
    expect(page.get_by_test_id("ev3-error")).to_be_hidden()
    second = dashboard.hook("sessionId")
    assert isinstance(second, str) and second != first
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'running'")
    page.get_by_test_id("drive-forward").click()
    dashboard.wait_for("h.pose !== null", timeout_ms=20_000)
    page.get_by_test_id("ev3-disconnect").click()
    dashboard.wait_for("h.state === 'finished'")
    assert page_errors == []


def test_a_killed_agent_shows_where_the_eye_is_and_the_session_resumes(
    dashboard: Dashboard, agent: Agent, screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    dashboard.configure(policy="teleop", max_steps=500, speed="0")
    connect(dashboard, agent.port)
    expect(page.locator("#ev3-status")).to_contain_text("connected to 127.0.0.1")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'running'")
    page.get_by_test_id("drive-forward").click()
    dashboard.wait_for("h.pose !== null", timeout_ms=20_000)
    banner = page.get_by_test_id("link-banner")
    expect(banner).to_be_hidden()

    agent.kill()
    page.get_by_test_id("drive-forward").click()  # the link finds out when it is used
    expect(banner).to_be_visible(timeout=20_000)
    expect(banner).to_contain_text("Robot link lost")
    dashboard.wait_for("h.linkLost === true")
    expect(page.locator("#state-badge")).to_have_attribute("data-link-lost", "true")
    screenshot("link-lost")

    agent.start()  # the brick is back on the same port
    dashboard.wait_for("h.state === 'running' && h.linkLost === false", timeout_ms=30_000)
    expect(banner).to_be_hidden()
    expect(page.get_by_test_id("session-error")).to_be_hidden()
    step = dashboard.hook("step")
    page.get_by_test_id("drive-forward").click()
    dashboard.wait_for(f"h.step > {step}", timeout_ms=20_000)  # it drives again without Resume
