"""Driving by hand: hold-to-drive on the drive pad and on the keys, Space and the pad's stop,
the pad's status line, and the keyboard-shortcut overlay."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def hold(dashboard: Dashboard, test_id: str, ms: int) -> None:
    """Press a drive pad button with the mouse, keep it down for ``ms``, let go."""
    box = dashboard.page.get_by_test_id(test_id).bounding_box()
    assert box is not None
    page = dashboard.page
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.wait_for_timeout(ms)
    page.mouse.up()


def settled_step(dashboard: Dashboard) -> int:
    """The step once the robot has stopped taking scans (none for 1.5 s)."""
    page = dashboard.page
    step = dashboard.hook("step")
    for _ in range(20):
        page.wait_for_timeout(1_500)
        now = dashboard.hook("step")
        if now == step:
            assert isinstance(now, int)
            return now
        step = now
    raise AssertionError("the robot kept driving after it was let go")


def test_hold_to_drive_on_the_pad_and_the_keys(
    dashboard: Dashboard, page_errors: list[str]
) -> None:
    page = dashboard.page
    dashboard.select_world("arena")
    pad = page.get_by_test_id("drive-pad")
    expect(pad).to_be_hidden()  # nothing to drive yet
    dashboard.configure(policy="teleop", max_steps=500, speed="5")
    page.get_by_test_id("start").click()
    expect(pad).to_be_visible()
    dashboard.wait_for("h.state === 'running'")

    # a tap: one command, one scan after it
    page.get_by_test_id("drive-forward").click()
    dashboard.wait_for("h.pose !== null")
    first = settled_step(dashboard)
    start = dashboard.hook("pose")
    assert isinstance(start, list)

    # a hold keeps driving, and the robot stops once it is let go
    hold(dashboard, "drive-forward", 1_500)
    after_hold = settled_step(dashboard)
    assert after_hold >= first + 2, "a held button sends its command again"
    moved = dashboard.hook("pose")
    assert isinstance(moved, list)
    assert math.hypot(moved[0] - start[0], moved[1] - start[1]) > 0.05

    # the keys the same way: hold A to turn
    page.get_by_test_id("map-canvas").focus()
    page.keyboard.down("a")
    page.wait_for_timeout(1_200)
    page.keyboard.up("a")
    settled_step(dashboard)
    turned = dashboard.hook("pose")
    assert isinstance(turned, list)
    assert abs(math.remainder(turned[2] - moved[2], math.tau)) > 0.2

    # the pad's status line says what the robot does
    expect(page.get_by_test_id("drive-status")).not_to_be_empty()

    # stop from the pad and from Space leave the robot where it is
    hold(dashboard, "drive-back", 900)
    page.get_by_test_id("drive-stop").click()
    stopped = settled_step(dashboard)
    page.keyboard.press(" ")
    page.wait_for_timeout(1_000)
    assert dashboard.hook("step") == stopped
    assert page_errors == []


def test_question_mark_lists_the_shortcuts(dashboard: Dashboard) -> None:
    page = dashboard.page
    overlay = page.get_by_test_id("shortcuts")
    expect(overlay).to_be_hidden()
    page.locator("body").press("?")
    expect(overlay).to_be_visible()
    expect(overlay).to_contain_text("Space")
    expect(overlay).to_contain_text("hold to keep going")
    page.keyboard.press("Escape")
    expect(overlay).to_be_hidden()
    # typing "?" in a field types it
    page.locator("#particles").press("?")
    expect(overlay).to_be_hidden()
