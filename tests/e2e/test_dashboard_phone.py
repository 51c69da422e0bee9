"""The dashboard on a phone, 390 x 844 with touch: nothing scrolls sideways, the map and Start
are on the first screen, the panels are a drawer, the drive pad is under the thumb, and the map
pans with one finger and zooms with two."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Browser, Page, expect

from tests.e2e.conftest import Dashboard, LiveServer, sign_in

if TYPE_CHECKING:
    from playwright.sync_api import CDPSession

pytestmark = pytest.mark.e2e

PHONE = {"width": 390, "height": 844}


@pytest.fixture
def phone(browser: Browser, live_server: LiveServer, page_errors: list[str]) -> Iterator[Page]:
    context = browser.new_context(
        base_url=live_server.url,
        viewport=PHONE,
        device_scale_factor=2,
        is_mobile=True,
        has_touch=True,
    )
    context.set_default_timeout(10_000)
    sign_in(context, live_server)
    page = context.new_page()
    page.on("pageerror", lambda error: page_errors.append(f"page error: {error.message}"))
    try:
        yield page
    finally:
        context.close()


def on_first_screen(page: Page, test_id: str) -> None:
    box = page.get_by_test_id(test_id).bounding_box()
    assert box is not None, f"{test_id} is not shown"
    assert box["x"] >= 0 and box["x"] + box["width"] <= PHONE["width"], f"{test_id}: {box}"
    assert box["y"] >= 0 and box["y"] + box["height"] <= PHONE["height"], f"{test_id}: {box}"


def no_sideways_scroll(page: Page) -> None:
    width = page.evaluate("() => document.documentElement.scrollWidth")
    assert width <= PHONE["width"], f"the page is {width} px wide"


def touch(cdp: CDPSession, kind: str, points: list[tuple[float, float]]) -> None:
    cdp.send(
        "Input.dispatchTouchEvent",
        {
            "type": kind,
            "touchPoints": [{"x": x, "y": y, "id": i} for i, (x, y) in enumerate(points)],
        },
    )


def test_phone_layout_drawer_drive_pad_and_touch_gestures(
    phone: Page, page_errors: list[str], tmp_path: Path
) -> None:
    page = phone
    page.goto("/")
    page.wait_for_function("() => window.__ev3slam !== undefined")
    page.locator('[data-testid="world-gallery"] .world-card').first.wait_for(state="attached")
    dashboard = Dashboard(page)  # opened by hand: the gallery is in the closed drawer
    no_sideways_scroll(page)
    on_first_screen(page, "map-canvas")
    on_first_screen(page, "start")
    on_first_screen(page, "pause")
    expect(page.get_by_test_id("sessions-panel")).to_be_hidden()  # in the closed drawer

    # the drawer holds the panels: pick a world and the run settings there
    page.get_by_test_id("drawer-toggle").tap()
    expect(page.get_by_test_id("drawer-close")).to_be_in_viewport()
    sessions = page.get_by_test_id("sessions-panel")
    sessions.scroll_into_view_if_needed()  # the drawer scrolls: the world gallery comes first
    expect(sessions).to_be_in_viewport()
    no_sideways_scroll(page)
    dashboard.select_world("arena")
    dashboard.configure(policy="teleop", max_steps=500, speed="0")
    page.get_by_test_id("drawer-close").tap()
    expect(page.get_by_test_id("sessions-panel")).to_be_hidden()

    page.get_by_test_id("start").tap()
    dashboard.wait_for("h.state === 'running'")
    for test_id in ("drive-forward", "drive-back", "drive-left", "drive-right", "drive-stop"):
        on_first_screen(page, test_id)
    page.get_by_test_id("drive-forward").tap()
    dashboard.wait_for("h.pose !== null")
    no_sideways_scroll(page)
    page.screenshot(path=tmp_path / "phone.png")

    # one finger pans, two fingers zoom about their midpoint
    box = page.get_by_test_id("map-canvas").bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 3
    cdp = page.context.new_cdp_session(page)
    before = dashboard.hook("screenOf(0, 0)")
    assert isinstance(before, dict)
    touch(cdp, "touchStart", [(cx, cy)])
    for step in range(1, 6):
        touch(cdp, "touchMove", [(cx + 8 * step, cy + 4 * step)])
    touch(cdp, "touchEnd", [])
    after = dashboard.hook("screenOf(0, 0)")
    assert isinstance(after, dict)
    assert abs(after["x"] - before["x"] - 40) < 1.5 and abs(after["y"] - before["y"] - 20) < 1.5

    scale = dashboard.hook("viewScale")
    assert isinstance(scale, float | int)
    touch(cdp, "touchStart", [(cx - 30, cy), (cx + 30, cy)])
    for step in range(1, 6):
        touch(cdp, "touchMove", [(cx - 30 - 6 * step, cy), (cx + 30 + 6 * step, cy)])
    touch(cdp, "touchEnd", [])
    zoomed = dashboard.hook("viewScale")
    assert isinstance(zoomed, float | int)
    assert 1.8 < zoomed / scale < 2.2, f"60 px apart to 120 px zooms by 2, not {zoomed / scale}"
    no_sideways_scroll(page)
    assert page_errors == []


def test_desktop_keeps_the_sidebar(dashboard: Dashboard, screenshot: Callable[[str], Path]) -> None:
    page = dashboard.page
    expect(page.get_by_test_id("drawer-toggle")).to_be_hidden()
    expect(page.get_by_test_id("sessions-panel")).to_be_visible()
    on_desk = page.get_by_test_id("start").bounding_box()
    assert on_desk is not None and on_desk["y"] < 200  # above the map
    screenshot("desktop")
