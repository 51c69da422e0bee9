"""Smoke test: the built dashboard loads in a real browser and talks to the server."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect

import backend

pytestmark = pytest.mark.e2e


def test_dashboard_shows_server_health(
    page: Page, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page.goto("/")

    expect(page).to_have_title("EV3 SLAM")
    expect(page.get_by_role("heading", name="EV3 SLAM")).to_be_visible()
    health = page.get_by_test_id("health")
    expect(health).to_have_text(f"server ok (version {backend.__version__})")
    expect(health).to_have_attribute("data-state", "ok")

    shot = screenshot("health-ok")
    assert shot.stat().st_size > 0
    assert page_errors == []


def test_dashboard_says_when_the_server_is_unreachable(
    page: Page, screenshot: Callable[[str], Path]
) -> None:
    page.route("**/api/health", lambda route: route.abort("connectionrefused"))
    page.goto("/")

    health = page.get_by_test_id("health")
    expect(health).to_have_attribute("data-state", "error")
    expect(health).to_contain_text("server unreachable")
    screenshot("health-error")
