"""The default policy explores the arena and the session finishes by itself, saying why."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e

MAX_STEPS = 400


def test_exploring_the_arena_finishes_by_itself_when_it_is_explored(
    dashboard: Dashboard, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    expect(page.locator("#policy")).to_have_value("explore")  # the simulator's default
    dashboard.select_world("arena")
    dashboard.configure(policy=None, max_steps=MAX_STEPS, speed="0")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'finished'", timeout_ms=60_000)
    expect(page.locator("#state-badge")).to_have_text("finished · explored")
    scans = dashboard.hook("step")
    assert isinstance(scans, int) and 0 < scans + 1 < MAX_STEPS  # before the step limit
    print(f"the arena was explored in {scans + 1} scans")
    expect(page.get_by_test_id("session-error")).to_be_hidden()
    screenshot("explored")
    assert page_errors == []
