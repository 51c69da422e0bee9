"""World uploads in a real Chromium: a map_server YAML beside the image, negate and the
"Invert" suggestion for a maze drawn white on black, and a preview that shows the walls the
simulator will use (map_server's rule on a smoothly reduced copy), read back from the canvas."""

from __future__ import annotations

import base64
import io
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import numpy as np
import pytest
from PIL import Image, ImageDraw
from playwright.sync_api import Page, Route, expect

from backend.service.access import LOOPBACK_NAMES

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e

# The preview's colours (frontend/src/world_upload.ts, CLASS_COLOURS).
FREE_RGB = (255, 255, 255)
UNKNOWN_RGB = (92, 104, 122)
OCCUPIED_RGB = (17, 24, 39)
X = "\N{MULTIPLICATION SIGN}"  # as the dashboard writes sizes


@pytest.fixture(autouse=True)
def offline(page: Page) -> Iterator[list[str]]:
    """Whatever is not loopback never leaves the browser (the machine has no internet)."""
    blocked: list[str] = []

    def only_loopback(route: Route) -> None:
        if urlsplit(route.request.url).hostname in LOOPBACK_NAMES:
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort("internetdisconnected")

    page.route("**/*", only_loopback)
    yield blocked
    assert blocked == []


def maze(width: int = 160, height: int = 120, *, inverted: bool = False) -> Image.Image:
    """A maze at 1 cm per pixel: an outer wall and two inner walls, black on white."""
    image = Image.new("L", (width, height), 255)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, width - 1, height - 1), outline=0, width=3)
    draw.rectangle((55, 0, 58, 75), fill=0)
    draw.rectangle((105, 45, 108, height - 1), fill=0)
    if inverted:
        image = Image.fromarray(255 - np.asarray(image))
    return image


def png(image: Image.Image) -> bytes:
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def file(name: str, data: bytes, mime: str) -> dict[str, Any]:
    return {"name": name, "mimeType": mime, "buffer": data}


def open_upload(dashboard: Dashboard) -> Page:
    page = dashboard.page
    page.locator("#upload-panel summary").click()
    return page


def wait_rendered(page: Page, rule: str) -> None:
    """Until the preview shows the image binarised with `rule` ("negate occupied free")."""
    page.wait_for_function(
        "(rule) => { const c = document.querySelector('[data-testid=world-preview]');"
        " return c.dataset.rendered === rule && c.style.visibility !== 'hidden'; }",
        arg=rule,
    )


def preview_pixels(page: Page) -> tuple[np.ndarray, float]:
    """The preview canvas's RGB pixels (rows, cols, 3), read back from the canvas as a PNG
    (lossless, and far quicker to hand over than an array of numbers), and its width."""
    url = page.get_by_test_id("world-preview").evaluate("(canvas) => canvas.toDataURL('image/png')")
    image = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    return np.asarray(image), float(image.width)


def at(pixels: np.ndarray, canvas_width: float, image_width: int, x: int, y: int) -> tuple:
    """The canvas colour over image pixel (x, y)."""
    scale = canvas_width / image_width
    return tuple(int(v) for v in pixels[int((y + 0.5) * scale), int((x + 0.5) * scale)])


def uploaded_world(page: Page, name: str) -> dict[str, Any]:
    worlds = page.request.get("/api/worlds").json()
    matches = [w for w in worlds if w["name"] == name]
    assert len(matches) == 1, [w["name"] for w in worlds]
    return matches[0]


def test_an_upload_with_a_yaml_uses_its_resolution_and_origin(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = open_upload(dashboard)
    yaml_text = (
        "image: somewhere/else.pgm\nresolution: 0.02\norigin: [1.0, 2.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.7\nfree_thresh: 0.25\n"
    )
    # The YAML chosen in the image input goes to the YAML slot rather than "not an image".
    page.get_by_test_id("world-upload").set_input_files(
        file("e2e-yaml-maze.yaml", yaml_text.encode(), "application/yaml")
    )
    expect(page.get_by_test_id("world-yaml-status")).to_contain_text("e2e-yaml-maze.yaml")
    expect(page.get_by_test_id("world-yaml-status")).to_contain_text("0.02 m/px")
    expect(page.locator("#drop-text")).to_contain_text("choose its image (else.pgm)")
    expect(page.get_by_test_id("error")).to_be_hidden()
    assert page.get_by_test_id("world-yaml").evaluate("(input) => input.files[0].name") == (
        "e2e-yaml-maze.yaml"
    )
    expect(page.get_by_test_id("world-resolution")).to_have_value("0.02")
    expect(page.get_by_test_id("world-origin-x")).to_have_value("1")
    expect(page.get_by_test_id("world-origin-y")).to_have_value("2")
    expect(page.get_by_test_id("world-occupied-thresh")).to_have_value("0.7")
    expect(page.get_by_test_id("world-free-thresh")).to_have_value("0.25")
    expect(page.get_by_test_id("world-negate")).not_to_be_checked()
    expect(page.get_by_test_id("world-submit")).to_be_disabled()  # no image yet

    # A large image first, then the real one: the hint tells the last one's size only.
    page.get_by_test_id("world-upload").set_input_files(
        file("big.png", png(Image.new("L", (1200, 900), 255)), "image/png")
    )
    expect(page.locator("#start-hint")).to_contain_text(f"(1200 {X} 900 px)")
    page.get_by_test_id("world-upload").set_input_files(
        file("e2e-yaml-maze.png", png(maze()), "image/png")
    )
    wait_rendered(page, "0 0.7 0.25")
    hint = page.locator("#start-hint")
    expect(hint).to_contain_text(f"3.20 {X} 2.40 m (160 {X} 120 px)")
    expect(hint).not_to_contain_text("1200")
    screenshot("with-yaml")
    page.get_by_test_id("world-submit").click()

    selected = page.locator('[data-testid="world-gallery"] .world-card.selected')
    expect(selected).to_contain_text("e2e-yaml-maze")
    expect(selected).to_contain_text(f"3.20 {X} 2.40 m")
    expect(page.get_by_test_id("error")).to_be_hidden()
    world = uploaded_world(page, "e2e-yaml-maze")
    assert world["resolution_m"] == 0.02
    assert world["origin"] == [1.0, 2.0]
    assert (world["occupied_thresh"], world["free_thresh"], world["negate"]) == (0.7, 0.25, False)
    x, y, _ = world["start"]  # the roomiest spot, in the YAML's frame
    assert 1.0 < x < 4.2 and 2.0 < y < 4.4
    # the form is empty again, the YAML slot too
    expect(page.get_by_test_id("world-yaml-status")).to_contain_text("none")
    assert page_errors == []


def test_an_inverted_maze_is_offered_invert_and_uploads_with_negate(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = open_upload(dashboard)
    gallery = page.locator('[data-testid="world-gallery"] .world-card')
    worlds_before = gallery.count()
    page.get_by_test_id("world-upload").set_input_files(
        file("e2e-inverted.png", png(maze(inverted=True)), "image/png")
    )
    wait_rendered(page, "0 0.65 0.196")
    suggestion = page.get_by_test_id("world-invert-suggestion")
    expect(suggestion).to_be_visible()
    expect(suggestion).to_contain_text("white walls on black")
    pixels, width = preview_pixels(page)
    assert at(pixels, width, 160, 30, 60) == OCCUPIED_RGB  # the black floor reads as wall
    assert at(pixels, width, 160, 1, 60) == FREE_RGB  # the white outer wall as floor
    screenshot("inverted")

    # Without negate the server refuses it, and says it looks inverted.
    page.get_by_test_id("world-submit").click()
    error = page.get_by_test_id("error")
    expect(error).to_be_visible()
    expect(error).to_contain_text("it looks inverted: white walls on black? upload with negate")
    assert gallery.count() == worlds_before

    # One click: negate set, the preview redrawn, the suggestion gone.
    page.get_by_test_id("world-invert").click()
    expect(page.get_by_test_id("world-negate")).to_be_checked()
    wait_rendered(page, "1 0.65 0.196")
    expect(suggestion).to_be_hidden()
    pixels, width = preview_pixels(page)
    assert at(pixels, width, 160, 30, 60) == FREE_RGB
    assert at(pixels, width, 160, 1, 60) == OCCUPIED_RGB
    screenshot("inverted-negated")
    page.get_by_test_id("world-submit").click()
    expect(page.locator('[data-testid="world-gallery"] .world-card.selected')).to_contain_text(
        "e2e-inverted"
    )
    expect(error).to_be_hidden()
    world = uploaded_world(page, "e2e-inverted")
    assert world["negate"] is True
    walls = Image.open(io.BytesIO(page.request.get(world["image_url"]).body()))
    assert np.array_equal(np.asarray(walls) == 0, np.asarray(maze()) == 0)  # black on white
    # The refused upload's 422 is the one line Chromium logs.
    assert [e for e in page_errors if "status of 422" not in e] == []


def test_the_preview_shows_the_binarised_walls_not_the_picture(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = open_upload(dashboard)
    photo = np.asarray(maze()).copy()
    photo[10:40, 70:100] = 128  # occupancy 0.5: unknown, so wall in the simulator
    photo[50:80, 10:40] = 215  # occupancy 0.16: floor
    page.get_by_test_id("world-upload").set_input_files(
        file("e2e-grey.png", png(Image.fromarray(photo)), "image/png")
    )
    wait_rendered(page, "0 0.65 0.196")
    pixels, width = preview_pixels(page)
    palette = {FREE_RGB, UNKNOWN_RGB, OCCUPIED_RGB}
    colours = {tuple(int(v) for v in c) for c in np.unique(pixels.reshape(-1, 3), axis=0)}
    assert colours <= palette, colours - palette  # binarised: no grey of the picture's own
    assert at(pixels, width, 160, 85, 25) == UNKNOWN_RGB
    assert at(pixels, width, 160, 25, 65) == FREE_RGB
    assert at(pixels, width, 160, 56, 30) == OCCUPIED_RGB
    assert at(pixels, width, 160, 130, 20) == FREE_RGB
    # A higher free threshold makes the grey floor, at once.
    page.get_by_test_id("world-free-thresh").fill("0.6")
    wait_rendered(page, "0 0.65 0.6")
    pixels, width = preview_pixels(page)
    assert at(pixels, width, 160, 85, 25) == FREE_RGB
    screenshot("grey")

    # A 3000 x 2500 image is reduced smoothly before thresholding: a fine checkerboard (half
    # black) comes out as one even grey, never an aliased pattern, on a canvas of the
    # preview's size; a 3 px wall survives.
    big = np.full((2500, 3000), 255, dtype=np.uint8)
    big[:30, :] = big[-30:, :] = 0
    big[:, :30] = big[:, -30:] = 0
    yy, xx = np.mgrid[500:1500, 500:1500]
    big[500:1500, 500:1500] = np.where((yy + xx) % 2 == 0, 0, 255).astype(np.uint8)
    big[:, 2000:2003] = 0  # a thin wall, 3 px
    page.get_by_test_id("world-upload").set_input_files(
        file("e2e-big.png", png(Image.fromarray(big)), "image/png")
    )
    wait_rendered(page, "0 0.65 0.6")
    expect(page.locator("#start-hint")).to_contain_text(f"(3000 {X} 2500 px)")
    pixels, width = preview_pixels(page)
    preview_width = page.get_by_test_id("world-preview").evaluate(
        "(c) => c.parentElement.clientWidth * window.devicePixelRatio"
    )
    assert width == round(preview_width) < 1000  # the preview's pixels, not the image's
    scale = width / 3000
    inner = pixels[int(600 * scale) : int(1400 * scale), int(600 * scale) : int(1400 * scale)]
    assert inner.size > 0
    # occupancy 0.5 is below the free threshold 0.6 now: all floor, evenly
    assert {tuple(int(v) for v in c) for c in np.unique(inner.reshape(-1, 3), axis=0)} == {FREE_RGB}
    page.get_by_test_id("world-free-thresh").fill("0.196")
    wait_rendered(page, "0 0.65 0.196")
    pixels, width = preview_pixels(page)
    inner = pixels[int(600 * scale) : int(1400 * scale), int(600 * scale) : int(1400 * scale)]
    assert {tuple(int(v) for v in c) for c in np.unique(inner.reshape(-1, 3), axis=0)} == {
        UNKNOWN_RGB
    }
    column = pixels[int(1700 * scale) : int(2400 * scale), int(2001.5 * scale)]
    assert all(tuple(int(v) for v in c) != FREE_RGB for c in column)  # the thin wall shows
    screenshot("large")
    assert page_errors == []
