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


@pytest.fixture
def agent_port() -> Iterator[int]:
    """ev3_agent on the simulated labyrinth, listening on a free port of 127.0.0.1."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = int(probe.getsockname()[1])
    agent = REPO_ROOT / "ev3_agent" / "ev3_agent.py"
    world = REPO_ROOT / "sim_worlds" / "labyrinth.yaml"
    process = subprocess.Popen(
        [
            sys.executable,
            str(agent),
            "--hardware",
            "sim",
            "--world",
            str(world),
            *AGENT_ARGS,
            "--port",
            str(port),
        ],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        assert process.stdout is not None
        while True:
            line = process.stdout.readline()
            if line.startswith("LISTENING"):
                break
            if not line and process.poll() is not None:
                pytest.fail(f"ev3_agent exited with {process.returncode} before listening")
            if time.monotonic() > deadline:
                pytest.fail("ev3_agent did not start listening within 30 s")
        yield port
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()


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
