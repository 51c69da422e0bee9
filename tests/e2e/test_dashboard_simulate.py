"""Upload a maze image, set its start pose on the preview, and watch wall-following map it."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from PIL import Image, ImageDraw
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def maze_png() -> bytes:
    """A 1.6 x 1.2 m maze at 1 cm per pixel: outer walls and two inner walls."""
    image = Image.new("L", (160, 120), 255)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, 159, 119), outline=0, width=3)
    draw.rectangle((55, 0, 58, 75), fill=0)
    draw.rectangle((105, 45, 108, 119), fill=0)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def test_upload_a_maze_and_map_it_with_wall_following(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    screenshot("opened")
    assert dashboard.canvas_pixels("world") > 1000  # the selected world's walls are drawn
    assert dashboard.canvas_pixels("dark") == 0  # and no map yet

    page.locator("#upload-panel summary").click()
    page.get_by_test_id("world-upload").set_input_files(
        {"name": "e2e-maze.png", "mimeType": "image/png", "buffer": maze_png()}
    )
    preview = page.locator("#upload-preview")
    expect(preview).to_be_visible()
    preview.scroll_into_view_if_needed()  # below the world gallery: the mouse must reach it
    box = preview.bounding_box()
    assert box is not None
    # click = position (x 0.25 m, y 0.3 m), drag to the right = heading 0
    scale = box["width"] / 160
    x0, y0 = box["x"] + 25 * scale, box["y"] + (120 - 30) * scale
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0 + 40, y0, steps=4)
    page.mouse.up()
    expect(page.locator("#start-hint")).to_contain_text("heading 0°")
    screenshot("start-pose")
    page.locator("#upload-submit").click()

    selected = page.locator('[data-testid="world-gallery"] .world-card.selected')
    expect(selected).to_contain_text("e2e-maze")
    expect(page.get_by_test_id("error")).to_be_hidden()

    dashboard.configure(policy="wall-follow", max_steps=150, speed="0")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.connection === 'connected' && h.occupiedCells > 300")
    dashboard.wait_for("['finished', 'paused'].includes(h.state)", timeout_ms=30_000)
    dashboard.wait_for("h.framesDrawn > 0")
    page.wait_for_timeout(200)  # one more animation frame after the last update
    assert dashboard.canvas_pixels("dark") > 500
    assert dashboard.hook("tileCount") > 4
    stats = page.get_by_test_id("stats")
    expect(stats).to_contain_text("150 / 150")
    expect(page.locator("#stat-error")).to_contain_text("cm")
    screenshot("mapped")
    assert page_errors == []


def cursor_xy(text: str | None) -> tuple[float, float]:
    """'x 0.720 m, y -0.960 m' -> (0.72, -0.96)."""
    assert text, "the cursor coordinates are empty"
    x_part, y_part = text.split(",")
    return float(x_part.split()[1]), float(y_part.split()[1])


def test_pan_zoom_and_fit(dashboard: Dashboard, screenshot: Callable[[str], Path]) -> None:
    page = dashboard.page
    dashboard.select_world("labyrinth")
    canvas = page.get_by_test_id("map-canvas")
    box = canvas.bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    expect(page.locator("#cursor")).to_contain_text(" m, y ")
    before = page.locator("#cursor").text_content()
    page.mouse.wheel(0, -600)
    page.wait_for_timeout(100)
    page.mouse.move(cx + 1, cy)
    page.mouse.move(cx, cy)
    # zooming keeps the point under the cursor where it is (to a pixel of the new scale)
    assert cursor_xy(page.locator("#cursor").text_content()) == pytest.approx(
        cursor_xy(before), abs=0.003
    )
    walls_zoomed = dashboard.canvas_pixels("world")
    page.mouse.down()
    page.mouse.move(cx + 200, cy + 50, steps=5)
    page.mouse.up()
    page.mouse.move(cx, cy)
    after = cursor_xy(page.locator("#cursor").text_content())
    start = cursor_xy(before)
    assert abs(after[0] - start[0]) + abs(after[1] - start[1]) > 0.05  # the map moved
    screenshot("zoomed")
    page.locator("#fit").click()
    page.wait_for_timeout(100)
    assert dashboard.canvas_pixels("world") != walls_zoomed


def test_the_hexagon_shows_that_its_walls_are_not_square(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    """The right-angle prior switches itself off in the bundled hexagon, and says so."""
    page = dashboard.page
    dashboard.select_world("hexagon")
    dashboard.configure(max_steps=80, particles=30)
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'finished'", timeout_ms=60_000)
    expect(page.get_by_test_id("stat-right-angles")).to_have_text("walls not square")
    screenshot("finished")
    assert page_errors == []
