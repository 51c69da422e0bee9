"""Run a short session and download the map: the PGM and YAML parse and show occupied cells."""

from __future__ import annotations

import io
import pickle
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
import yaml
from playwright.sync_api import Page, expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def parse_pgm(data: bytes) -> np.ndarray:
    """A binary (P5) PGM with 8-bit values; comments allowed in the header."""
    fields: list[bytes] = []
    position = 0
    while len(fields) < 4:
        while data[position : position + 1].isspace():
            position += 1
        if data[position : position + 1] == b"#":
            position = data.index(b"\n", position) + 1
            continue
        end = position
        while not data[end : end + 1].isspace():
            end += 1
        fields.append(data[position:end])
        position = end
    magic, width, height, maxval = fields
    assert magic == b"P5", f"not a binary PGM: {magic!r}"
    assert int(maxval) == 255
    pixels = np.frombuffer(data[position + 1 :], dtype=np.uint8)
    assert pixels.size == int(width) * int(height)
    return pixels.reshape(int(height), int(width))


def download(page: Page, test_id: str, folder: Path) -> bytes:
    with page.expect_download() as info:
        page.get_by_test_id(test_id).click()
    path = folder / info.value.suggested_filename
    info.value.save_as(path)
    return path.read_bytes()


def test_download_the_map(
    dashboard: Dashboard, tmp_path: Path, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    dashboard.select_world("labyrinth")
    dashboard.configure(policy="wall-follow", max_steps=80, speed="0")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'finished'", timeout_ms=30_000)

    menu = page.get_by_test_id("download-menu")
    menu.locator("summary").click()
    zip_link = page.get_by_test_id("download-zip")
    expect(zip_link).to_have_attribute(
        "href", f"/api/sessions/{dashboard.hook('sessionId')}/map.zip"
    )
    screenshot("menu")

    archive = zipfile.ZipFile(io.BytesIO(download(page, "download-zip", tmp_path)))
    names = set(archive.namelist())
    assert {"map.pgm", "map.yaml"} <= names, names
    meta = yaml.safe_load(archive.read("map.yaml"))
    assert meta["image"] == "map.pgm"
    assert meta["mode"] == "trinary"
    assert meta["resolution"] == pytest.approx(0.01)
    assert len(meta["origin"]) == 3
    cells = parse_pgm(archive.read("map.pgm"))
    occupied = int(np.count_nonzero(cells == 0))
    free = int(np.count_nonzero(cells == 254))
    assert occupied > 100, f"only {occupied} occupied cells"
    assert free > occupied
    assert set(np.unique(cells)) <= {0, 205, 254}

    pgm = parse_pgm(download(page, "download-pgm", tmp_path))
    assert np.array_equal(pgm, cells)
    png = download(page, "download-png", tmp_path)
    assert png.startswith(b"\x89PNG")
    # the final snapshot has the quads tree too (left out while a session runs)
    assert pickle.loads(download(page, "download-quadtree", tmp_path)) is not None
    trajectory = download(page, "download-trajectory", tmp_path).decode().splitlines()
    assert trajectory[0] == "t,x,y,theta"
    assert len(trajectory) == 81

    # a reload shows the same session again (its id is in the address)
    session = dashboard.hook("sessionId")
    page.reload()
    dashboard.wait_for(f"h.sessionId === '{session}' && h.tileCount > 0")
    expect(page.locator("#state-badge")).to_have_text("finished · step limit")
    expect(page.get_by_test_id("download-zip")).to_have_attribute("href", re.compile("map.zip$"))
    assert page_errors == []
