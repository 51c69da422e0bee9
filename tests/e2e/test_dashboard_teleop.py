"""Drive the simulated EV3 with the keyboard (teleop policy) and see the estimated pose move."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def test_drive_with_the_keys(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    dashboard.select_world("arena")
    dashboard.configure(policy="teleop", max_steps=500, speed="0")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.connection === 'connected' && h.state === 'running'")
    page.get_by_test_id("map-canvas").focus()

    # a teleop session scans when a command waits: the first key gives the first pose
    page.keyboard.press("w")
    dashboard.wait_for("h.pose !== null")
    start = dashboard.hook("pose")
    assert isinstance(start, list)
    for key in ["w", "ArrowUp", "w", "ArrowUp"]:
        page.keyboard.press(key)
        page.wait_for_timeout(150)
    dashboard.wait_for(
        f"h.pose && Math.hypot(h.pose[0] - {start[0]}, h.pose[1] - {start[1]}) > 0.1"
    )
    moved = dashboard.hook("pose")
    assert isinstance(moved, list)
    screenshot("forward")

    for key in ["a", "ArrowLeft", "a"]:
        page.keyboard.press(key)
        page.wait_for_timeout(150)
    dashboard.wait_for(f"h.pose && Math.abs(h.pose[2] - {moved[2]}) > 0.4")
    turned = dashboard.hook("pose")
    assert isinstance(turned, list)
    assert 0.4 < abs(math.remainder(turned[2] - moved[2], math.tau)) < 1.2  # 3 x 15° to the left

    # typing in a form field does not drive
    before = dashboard.hook("step")
    page.locator("#particles").focus()
    page.keyboard.press("w")
    page.keyboard.press("w")
    page.wait_for_timeout(500)
    assert dashboard.hook("step") == before
    expect(page.locator("#stat-steps")).to_contain_text(" / 500")
    screenshot("turned")
    page.get_by_test_id("pause").click()
    assert page_errors == []
