"""Plots over time and the time slider: the figures grow while a session runs, a finished one
shows them whole, and the slider redraws the robot and its path at any step."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e

STEPS = 40


def test_plots_grow_live_and_the_slider_scrubs_a_finished_session(
    dashboard: Dashboard, page_errors: list[str]
) -> None:
    page = dashboard.page
    plots = page.get_by_test_id("plots")
    expect(plots).to_be_hidden()  # no session yet
    dashboard.select_world("arena")
    dashboard.configure(policy="explore", max_steps=STEPS, speed="20")
    page.get_by_test_id("start").click()
    expect(plots).to_be_visible()
    dashboard.wait_for("h.step !== null && h.step >= 5")
    # four charts, drawn by uPlot on canvases of the page itself
    expect(plots.locator("figure")).to_have_count(4)
    expect(plots.locator("canvas").first).to_be_visible()

    dashboard.wait_for("h.state === 'finished'", timeout_ms=60_000)
    slider = page.get_by_test_id("time-slider")
    session_id = dashboard.hook("sessionId")
    history = page.request.get(f"/api/sessions/{session_id}/history").json()
    steps = page.request.get(f"/api/sessions/{session_id}").json()["steps"]
    assert 5 < steps <= STEPS  # the arena may be explored before the step limit
    assert history["steps"] == list(range(steps))  # a row for every step
    expect(slider).to_have_attribute("max", str(steps - 1))
    expect(page.get_by_test_id("time-slider-label")).to_contain_text(f"/ {steps}")
    assert dashboard.hook("scrubPose") is None  # at the end: the latest step, live

    middle = steps // 2
    slider.evaluate(
        "(input, value) => { input.value = String(value);"
        " input.dispatchEvent(new Event('input', {bubbles: true})); }",
        middle,
    )
    expect(page.get_by_test_id("time-slider-label")).to_contain_text(f"step {middle + 1} / {steps}")
    scrubbed = dashboard.hook("scrubPose")
    assert isinstance(scrubbed, list)
    expected = history["pose"][middle]
    assert max(abs(a - b) for a, b in zip(scrubbed, expected, strict=True)) < 1e-6
    final = dashboard.hook("pose")
    assert isinstance(final, list) and scrubbed != final

    slider.evaluate(
        "(input, value) => { input.value = String(value);"
        " input.dispatchEvent(new Event('input', {bubbles: true})); }",
        steps - 1,
    )
    dashboard.wait_for("h.scrubPose === null")
    assert page_errors == []
