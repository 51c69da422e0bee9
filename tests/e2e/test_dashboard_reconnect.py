"""When the WebSocket drops, the dashboard says so, reconnects, and resynchronises."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def test_the_view_recovers_after_the_socket_drops(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    dashboard.select_world("labyrinth")
    # 20x real time: a step every few tenths of a second, so frames keep coming for a while
    dashboard.configure(policy="wall-follow", max_steps=2000, speed="20")
    page.get_by_test_id("start").click()
    link = page.get_by_test_id("connection")
    expect(link).to_have_attribute("data-state", "connected")
    dashboard.wait_for("h.tileCount > 0 && h.step >= 2")
    tiles_before = dashboard.hook("tileCount")
    assert isinstance(tiles_before, int)

    dashboard.page.evaluate(
        """() => {
        window.__states = [];
        new MutationObserver(() => window.__states.push(
            document.querySelector('[data-testid="connection"]').dataset.state
        )).observe(document.querySelector('[data-testid="connection"]'), {attributes: true});
        window.__ev3slam.dropConnection();
    }"""
    )
    expect(link).to_have_attribute("data-state", "connected")
    states = page.evaluate("() => window.__states")
    assert "waiting" in states, states  # it said the connection was lost
    received = dashboard.hook("framesReceived")
    assert isinstance(received, int)
    # frames flow again, starting with a snapshot that rebuilds the map
    dashboard.wait_for(f"h.framesReceived > {received + 2}")
    dashboard.wait_for(f"h.tileCount >= {tiles_before}")
    screenshot("recovered")
    page.get_by_test_id("pause").click()
    expect(page.locator("#state-badge")).to_have_text("paused")
    assert page_errors == []
