"""Replay a recorded log from the dashboard: a simulator log brings its world, the Intel
Research Lab log maps without one, and a log the server cannot read is refused in words."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Request, expect

from backend.logs.datasets import REPO_ROOT

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e


def record_labyrinth_log(out: Path, steps: int = 60) -> Path:
    """A simulator log written by the CLI, as a user would make one."""
    subprocess.run(
        [
            sys.executable,
            "-m",
            "backend",
            "record",
            "--world",
            str(REPO_ROOT / "sim_worlds" / "labyrinth.yaml"),
            "--policy",
            "wall-follow",
            "--steps",
            str(steps),
            "--seed",
            "2",
            "--out",
            str(out),
        ],
        check=True,
        cwd=REPO_ROOT,
        capture_output=True,
        timeout=120,
    )
    return out


def replay(dashboard: Dashboard, log: Path) -> None:
    page = dashboard.page
    page.locator("#replay-panel summary").click()
    page.get_by_test_id("log-upload").set_input_files(str(log))
    page.get_by_test_id("log-replay").click()


def test_a_simulator_log_replays_on_its_world(
    dashboard: Dashboard, tmp_path: Path, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    log = record_labyrinth_log(tmp_path / "labyrinth-run.jsonl")
    dashboard.select_world("arena")  # another world is selected: the log's own must replace it
    dashboard.configure(max_steps=60, particles=30)
    replay(dashboard, log)
    dashboard.wait_for("h.state === 'finished' && h.step >= 59", timeout_ms=60_000)
    page = dashboard.page
    expect(page.locator('[data-testid="world-gallery"] .world-card.selected')).to_have_attribute(
        "data-world", "labyrinth"
    )
    assert int(dashboard.hook("occupiedCells")) > 50  # type: ignore[call-overload]
    assert dashboard.hook("truth") is not None  # the log's true poses came along
    dashboard.wait_for("h.framesDrawn > 0")
    assert dashboard.canvas_pixels("dark") > 50
    expect(page.get_by_test_id("log-error")).to_be_hidden()
    screenshot("replayed-simulator-log")
    assert page_errors == []


def test_the_intel_log_replays_without_a_world(
    dashboard: Dashboard, intel_log: Path, screenshot: Callable[[str], Path]
) -> None:
    dashboard.configure(max_steps=25, particles=10)
    replay(dashboard, intel_log)
    dashboard.wait_for("h.state === 'finished'", timeout_ms=60_000)
    assert dashboard.hook("step") == 24  # step counts from 0: 25 scans of the log
    assert int(dashboard.hook("occupiedCells")) > 100  # type: ignore[call-overload]
    assert dashboard.hook("truth") is None
    screenshot("replayed-intel-log")


def test_an_unreadable_log_is_refused_with_its_line_number(
    dashboard: Dashboard, tmp_path: Path
) -> None:
    good = record_labyrinth_log(tmp_path / "good.jsonl", steps=3).read_text().splitlines()
    broken = tmp_path / "broken.jsonl"
    broken.write_text(
        "\n".join([good[0], good[1], '{"type": "step", "t": "soon"}', good[3]]) + "\n"
    )
    sessions_before = dashboard.page.evaluate("fetch('/api/sessions').then(r => r.json())")
    replay(dashboard, broken)
    error = dashboard.page.get_by_test_id("log-error")
    expect(error).to_be_visible()
    expect(error).to_contain_text("line 3")
    assert "HTTP" not in (error.text_content() or "")
    assert dashboard.hook("sessionId") is None
    sessions_after = dashboard.page.evaluate("fetch('/api/sessions').then(r => r.json())")
    assert len(sessions_after) == len(sessions_before)  # nothing was created


def test_a_finished_replay_runs_again_and_a_picked_world_starts_a_simulator_run(
    dashboard: Dashboard, tmp_path: Path
) -> None:
    """Start after a replay replays the same log (the wall prior left to the server unless the
    box was set); picking a world then makes Start a simulator run."""
    log = record_labyrinth_log(tmp_path / "run.jsonl", steps=15)
    page = dashboard.page
    created: list[dict[str, object]] = []

    def on_request(request: Request) -> None:
        if request.method == "POST" and request.url.endswith("/api/sessions"):
            created.append(request.post_data_json)

    page.on("request", on_request)
    dashboard.configure(max_steps=100, particles=10)  # more than the log has: it ends first
    replay(dashboard, log)
    dashboard.wait_for("h.state === 'finished'", timeout_ms=60_000)
    # a log played to its end is a normal end, not an error
    expect(page.locator("#state-badge")).to_have_text("finished · end of log")
    expect(page.get_by_test_id("session-error")).to_be_hidden()
    first = dashboard.hook("sessionId")
    assert created[0]["source"] == "log" and "rectilinear_walls" not in created[0]

    start = page.get_by_test_id("start")
    expect(start).to_have_text("Replay again")
    start.click()
    dashboard.wait_for(f"h.sessionId !== '{first}' && h.state === 'finished'", timeout_ms=60_000)
    assert created[1]["source"] == "log" and created[1]["log_id"] == created[0]["log_id"]
    second = dashboard.hook("sessionId")

    page.get_by_test_id("square-walls").uncheck()  # set by hand: now it is sent
    start.click()
    dashboard.wait_for(f"h.sessionId !== '{second}' && h.state === 'finished'", timeout_ms=60_000)
    assert created[2]["rectilinear_walls"] is False

    dashboard.select_world("arena")
    expect(start).to_have_text("Start")
    start.click()
    dashboard.wait_for("h.state === 'running' || h.state === 'finished'", timeout_ms=30_000)
    assert created[3]["source"] == "sim" and created[3]["world_id"] == "arena"
