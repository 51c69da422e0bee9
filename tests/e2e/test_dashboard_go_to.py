"""Click-to-go: the "Go to" tool sends the simulated EV3 to a point picked on the map."""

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

# The arena is a 1.26 x 0.96 m box; the robot starts in its middle, at (0.63, 0.48), and a
# simulated session maps in the world frame, which the dashboard draws.
GOAL = (0.35, 0.3)


def click_map(dashboard: Dashboard, x_m: float, y_m: float, *, shift: bool = False) -> None:
    """Click the map canvas where the map-frame point (x, y) is drawn."""
    point = dashboard.page.evaluate(f"() => window.__ev3slam.screenOf({x_m}, {y_m})")
    assert isinstance(point, dict)
    dashboard.page.get_by_test_id("map-canvas").click(
        position={"x": point["x"], "y": point["y"]}, modifiers=["Shift"] if shift else []
    )


def test_click_to_go_drives_the_robot_to_the_point(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    dashboard.select_world("arena")
    dashboard.configure(policy="teleop", max_steps=500, speed="20")
    go_to = page.get_by_test_id("go-to")
    expect(go_to).to_be_disabled()  # no session to drive yet
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'running' && h.pose !== null")  # the first scan

    go_to.click()
    expect(go_to).to_have_attribute("aria-pressed", "true")
    click_map(dashboard, *GOAL)
    dashboard.wait_for("h.goal !== null")
    goal = dashboard.hook("goal")
    assert isinstance(goal, dict)
    assert math.hypot(goal["x"] - GOAL[0], goal["y"] - GOAL[1]) < 0.01  # a pixel is 2 mm
    dashboard.wait_for("h.goalPathPoints >= 2")  # the planned path, drawn while driving
    screenshot("driving")
    dashboard.wait_for(
        "h.goal.status === 'arrived' && h.truth"
        f" && Math.hypot(h.truth[0] - {goal['x']}, h.truth[1] - {goal['y']}) < 0.1",
        timeout_ms=30_000,
    )
    truth = dashboard.hook("truth")
    assert isinstance(truth, list)
    distance_m = math.hypot(truth[0] - goal["x"], truth[1] - goal["y"])
    print(f"click-to-go: the true pose ended {100 * distance_m:.1f} cm from the goal")
    assert distance_m < 0.1
    assert dashboard.hook("goalPathPoints") == 0  # arrived: no path left to draw
    drawn = dashboard.hook("goalPathsDrawn")
    assert isinstance(drawn, int) and drawn > 0
    expect(page.get_by_test_id("stat-goal")).to_have_text("arrived")
    screenshot("arrived")

    # A click beyond the walls is refused, and the page says why (in a wall, or unseen).
    click_map(dashboard, 0.005, 0.48)
    expect(page.get_by_test_id("session-error")).to_contain_text("Cannot go there: the goal is")
    assert dashboard.hook("goal") == goal | {"status": "arrived", "remaining_m": None}

    # Shift+click without the tool sets a goal too; a teleop key takes over.
    go_to.click()
    expect(go_to).to_have_attribute("aria-pressed", "false")
    click_map(dashboard, 0.9, 0.62, shift=True)
    dashboard.wait_for("h.goal && h.goal.x > 0.8")
    page.get_by_test_id("map-canvas").focus()
    page.keyboard.press("a")
    dashboard.wait_for("h.goal.status !== 'driving'")
    final = dashboard.hook("goal")
    assert isinstance(final, dict)
    assert final["status"] in ("cancelled", "arrived")  # arrived only if it was that quick
    page.get_by_test_id("pause").click()
    # the refused click above answered 422, which Chromium logs as a failed resource
    assert [e for e in page_errors if "422" not in e] == []
