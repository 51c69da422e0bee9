"""The sessions panel: every session with its state; open, stop and delete from the page, and
the running-sessions limit cleared from it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import APIRequestContext, expect

if TYPE_CHECKING:
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e

RUNNING_LIMIT = 8  # ServiceSettings.max_running_sessions, the e2e server's default


def row(dashboard: Dashboard, session_id: str):
    return dashboard.page.locator(f'[data-testid="session-row"][data-session-id="{session_id}"]')


def stop_everything(api: APIRequestContext) -> None:
    """Other tests share the server: start from no running session."""
    for info in api.get("/api/sessions").json():
        if info["live"] and info["state"] in ("created", "running", "paused", "disconnected"):
            api.post(f"/api/sessions/{info['id']}/control", data={"action": "stop"})


def running_teleop_session(api: APIRequestContext) -> str:
    """A session that stays running until stopped (teleop waits for commands)."""
    answer = api.post(
        "/api/sessions",
        data={"world_id": "arena", "policy": "teleop", "particles": 20, "autostart": True},
    )
    assert answer.status == 201, answer.text()
    return str(answer.json()["id"])


def test_open_stop_and_delete_from_the_panel(
    dashboard: Dashboard, api: APIRequestContext, page_errors: list[str]
) -> None:
    page = dashboard.page
    panel = page.get_by_test_id("sessions-panel")
    dashboard.select_world("arena")
    dashboard.configure(policy="teleop", max_steps=500, speed="0")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'running'")
    first = dashboard.hook("sessionId")
    assert isinstance(first, str)
    expect(row(dashboard, first)).to_have_attribute("data-state", "running")
    expect(row(dashboard, first)).to_have_class("session-row shown")

    # another world lets the session go from the view; it keeps running, and the panel finds it
    dashboard.select_world("hexagon")
    dashboard.wait_for("h.sessionId === null")
    expect(row(dashboard, first)).to_have_attribute("data-state", "running")
    row(dashboard, first).get_by_test_id("session-open").click()
    dashboard.wait_for(f"h.sessionId === '{first}' && h.state === 'running'")
    assert page.evaluate("() => window.location.hash") == f"#session={first}"
    assert dashboard.hook("shownWorld") == "arena"

    # stop: finished, with its reason; delete asks once more
    row(dashboard, first).get_by_test_id("session-stop").click()
    expect(row(dashboard, first)).to_have_attribute("data-state", "finished")
    expect(row(dashboard, first)).to_contain_text("stopped")
    delete = row(dashboard, first).get_by_test_id("session-delete")
    delete.click()
    expect(delete).to_have_text("Sure? Delete")
    assert api.get(f"/api/sessions/{first}").status == 200  # not yet
    delete.click()
    expect(row(dashboard, first)).to_have_count(0)
    assert api.get(f"/api/sessions/{first}").status == 404
    dashboard.wait_for("h.sessionId === null")  # the view let the deleted session go
    expect(panel).to_be_visible()
    assert page_errors == []


@pytest.fixture
def api(dashboard: Dashboard) -> Iterator[APIRequestContext]:
    """The page's own API client (its sign-in cookie); every session is stopped before and
    after the test, so that the others, which share the server, find room to run."""
    client = dashboard.page.request
    stop_everything(client)
    try:
        yield client
    finally:
        stop_everything(client)


def test_the_running_limit_is_cleared_from_the_page(
    dashboard: Dashboard, api: APIRequestContext
) -> None:
    page = dashboard.page
    ids = [running_teleop_session(api) for _ in range(RUNNING_LIMIT)]
    dashboard.select_world("arena")
    dashboard.configure(policy="teleop", max_steps=500, speed="0")
    page.get_by_test_id("start").click()
    expect(page.get_by_test_id("session-error")).to_contain_text("running")
    for session_id in ids:
        expect(row(dashboard, session_id)).to_have_attribute("data-state", "running")
    row(dashboard, ids[0]).get_by_test_id("session-stop").click()
    expect(row(dashboard, ids[0])).to_have_attribute("data-state", "finished")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'running'")
    mine = dashboard.hook("sessionId")

    # delete every finished one at once; the running ones stay
    stop_everything(api)
    expect(row(dashboard, ids[1])).to_have_attribute("data-state", "finished")
    page.get_by_test_id("sessions-delete-finished").click()
    for session_id in [*ids, mine]:
        expect(row(dashboard, str(session_id))).to_have_count(0)
    running = [s for s in api.get("/api/sessions").json() if s["state"] == "finished"]
    assert running == []
