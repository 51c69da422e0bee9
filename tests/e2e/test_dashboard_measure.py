"""The measuring tool: two taps on the map give the distance and bearing between them, and
each tap copies its coordinates."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import expect

if TYPE_CHECKING:
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def tap(dashboard: Dashboard, x_m: float, y_m: float) -> None:
    point = dashboard.page.evaluate(f"() => window.__ev3slam.screenOf({x_m}, {y_m})")
    assert isinstance(point, dict)
    dashboard.page.get_by_test_id("map-canvas").click(position={"x": point["x"], "y": point["y"]})


def test_two_taps_measure_distance_and_bearing_and_copy_coordinates(
    dashboard: Dashboard, page_errors: list[str]
) -> None:
    page = dashboard.page
    page.context.grant_permissions(["clipboard-read", "clipboard-write"])
    dashboard.select_world("arena")  # a world, no session: the tool measures the world too
    tool = page.get_by_test_id("measure-tool")
    tool.click()
    expect(tool).to_have_attribute("aria-pressed", "true")
    tap(dashboard, 0.2, 0.2)
    readout = page.get_by_test_id("measure-readout")
    expect(readout).to_contain_text("tap a second point")
    tap(dashboard, 0.8, 0.6)
    measurement = dashboard.hook("measurement")
    assert isinstance(measurement, dict)
    # the taps land on whole CSS pixels: a few millimetres at this zoom
    assert abs(measurement["distance_m"] - math.hypot(0.6, 0.4)) < 0.01
    assert abs(measurement["bearing_deg"] - math.degrees(math.atan2(0.4, 0.6))) < 1.0
    expect(readout).to_contain_text(f"{measurement['distance_m']:.3f} m at")
    copied = page.evaluate("() => navigator.clipboard.readText()")
    x_text, y_text = str(copied).split(", ")
    assert abs(float(x_text) - 0.8) < 0.01 and abs(float(y_text) - 0.6) < 0.01
    # Escape puts the tool away and clears the measurement
    page.keyboard.press("Escape")
    expect(tool).to_have_attribute("aria-pressed", "false")
    expect(readout).to_be_hidden()
    assert dashboard.hook("measurement") is None
    assert page_errors == []
