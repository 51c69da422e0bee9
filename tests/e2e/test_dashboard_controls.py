"""Step, start, pause and reset a session from the buttons; the stats and progress follow."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def test_step_start_pause_reset(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    start, pause, step, reset = (
        page.get_by_test_id(name) for name in ("start", "pause", "step", "reset")
    )
    expect(pause).to_be_disabled()
    expect(reset).to_be_disabled()
    dashboard.select_world("office")
    dashboard.configure(policy="wall-follow", max_steps=400, speed="5")

    step.click()  # creates the session and runs one scan and move
    dashboard.wait_for("h.state === 'paused' && h.step === 0")
    expect(page.locator("#state-badge")).to_have_text("paused")
    expect(page.locator("#stat-steps")).to_have_text("1 / 400")
    session = dashboard.hook("sessionId")
    step.click()
    dashboard.wait_for("h.step === 1")
    assert dashboard.hook("sessionId") == session  # the same session goes on

    start.click()
    dashboard.wait_for("h.state === 'running'")
    expect(start).to_be_disabled()
    expect(pause).to_be_enabled()
    dashboard.wait_for("h.step >= 4", timeout_ms=20_000)
    width = page.locator("#progress-bar").evaluate("e => parseFloat(e.style.width)")
    assert width > 0
    pause.click()
    dashboard.wait_for("h.state === 'paused'")
    paused_at = dashboard.hook("step")
    page.wait_for_timeout(700)
    assert dashboard.hook("step") == paused_at
    expect(start).to_have_text("Resume")
    screenshot("paused")

    reset.click()  # the same settings from the start: a new epoch, an empty map
    dashboard.wait_for("h.state === 'created' && h.step === null && h.tileCount === 0")
    assert dashboard.hook("sessionId") == session
    expect(page.locator("#stat-steps")).to_have_text("0 / 400")

    # other settings make the next start a new session
    page.fill("#particles", "30")
    expect(start).to_have_text("New run")
    start.click()
    dashboard.wait_for(f"h.sessionId !== '{session}' && h.state === 'running'")
    page.select_option("#speed", "0")  # speed changes apply to the running session
    dashboard.wait_for("h.state === 'finished'", timeout_ms=30_000)
    expect(page.locator("#stat-steps")).to_have_text("400 / 400")
    expect(page.locator("#stat-ess")).to_contain_text("of 30")
    expect(page.get_by_test_id("stat-right-angles")).to_have_text("in use")  # the office is square
    screenshot("finished")

    # The odometry layer (off at first) draws where the encoders alone put the robot.
    odometry = page.get_by_test_id("layer-odometry")
    expect(odometry).not_to_be_checked()
    assert dashboard.canvas_pixels("odometry") == 0
    drawn = dashboard.hook("framesDrawn")  # read first: the redraw can come before the next call
    odometry.check()
    dashboard.wait_for(f"h.framesDrawn > {drawn}")
    assert dashboard.canvas_pixels("odometry") > 200
    screenshot("odometry")

    # The wall prior is a run setting: switching it off makes the next start a new session.
    finished = dashboard.hook("sessionId")
    page.get_by_test_id("square-walls").uncheck()
    expect(start).to_have_text("New run")
    start.click()
    dashboard.wait_for(f"h.sessionId !== '{finished}'")
    settings = page.evaluate(
        "id => fetch('/api/sessions/' + id).then(r => r.json()).then(s => s.settings)",
        dashboard.hook("sessionId"),
    )
    assert settings["rectilinear_walls"] is False
    expect(page.get_by_test_id("stat-right-angles")).to_have_text("off")
    assert page_errors == []
