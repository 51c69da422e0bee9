"""Errors from the server are shown in words next to the form."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from PIL import Image
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def test_uploading_a_non_image_says_why(
    dashboard: Dashboard, screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    error = page.get_by_test_id("error")
    expect(error).to_be_hidden()
    worlds_before = page.locator('[data-testid="world-gallery"] .world-card').count()

    page.locator("#upload-panel summary").click()
    page.get_by_test_id("world-upload").set_input_files(
        {"name": "notes.png", "mimeType": "image/png", "buffer": b"these are not pixels\n"}
    )
    page.locator("#upload-submit").click()
    expect(error).to_be_visible()
    expect(error).to_contain_text("not an image")
    expect(error).to_contain_text("PNG, PGM or JPG")
    assert page.locator('[data-testid="world-gallery"] .world-card').count() == worlds_before
    screenshot("not-an-image")


def test_a_dropped_blank_image_is_refused_in_words(
    dashboard: Dashboard, screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    out = io.BytesIO()
    Image.new("L", (64, 48), 255).save(out, format="PNG")  # all white: no walls, a 422
    blank = out.getvalue()
    page.locator("#upload-panel summary").click()
    # dropped on the drop zone rather than picked
    transfer = page.evaluate_handle(
        """(bytes) => {
            const transfer = new DataTransfer();
            transfer.items.add(new File([new Uint8Array(bytes)], "blank.png", {type: "image/png"}));
            return transfer;
        }""",
        list(blank),
    )
    page.dispatch_event("#drop-zone", "drop", {"dataTransfer": transfer})
    expect(page.locator("#drop-text")).to_contain_text("blank.png")
    page.locator("#upload-submit").click()
    error = page.get_by_test_id("error")
    expect(error).to_be_visible()
    expect(error).to_contain_text("wall")
    assert "HTTP" not in (error.text_content() or "")
    screenshot("no-walls")
