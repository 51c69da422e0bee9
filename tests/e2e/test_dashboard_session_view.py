"""The view follows what the user chose: a reload shows the session's own speed, and picking
another world during a run shows that world at once and lets the session go from the view."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def running_session(dashboard: Dashboard, speed: float) -> str:
    body = {"world_id": "labyrinth", "particles": 10, "max_steps": 100_000, "speed": speed}
    created = dashboard.page.request.post("/api/sessions", data={**body, "autostart": True})
    assert created.status == 201, created.text()
    return str(created.json()["id"])


def reload_on(dashboard: Dashboard, session_id: str) -> None:
    """Open the page on a session's link, as a reload or a shared link does."""
    dashboard.page.goto(f"/#session={session_id}")
    dashboard.page.reload()  # a hash change alone does not load the page again
    dashboard.page.wait_for_function("() => window.__ev3slam !== undefined")


def test_a_reload_shows_the_speed_the_session_runs_at(dashboard: Dashboard) -> None:
    session_id = running_session(dashboard, speed=20.0)
    reload_on(dashboard, session_id)
    dashboard.wait_for(f"h.sessionId === '{session_id}' && h.state === 'running'")
    expect(dashboard.page.locator("#speed")).to_have_value("20")
    dashboard.page.request.post(f"/api/sessions/{session_id}/control", data={"action": "stop"})


def test_another_world_is_shown_at_once_and_the_session_let_go(dashboard: Dashboard) -> None:
    session_id = running_session(dashboard, speed=5.0)
    reload_on(dashboard, session_id)
    dashboard.wait_for(f"h.sessionId === '{session_id}' && h.shownWorld === 'labyrinth'")
    dashboard.select_world("arena")
    dashboard.wait_for("h.shownWorld === 'arena' && h.sessionId === null")
    assert "session=" not in dashboard.page.url  # the URL no longer names the old session
    expect(dashboard.page.get_by_test_id("start")).to_have_text("Start")
    dashboard.page.request.post(f"/api/sessions/{session_id}/control", data={"action": "stop"})
