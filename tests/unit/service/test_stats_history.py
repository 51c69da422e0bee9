"""The per-step history of a session's figures (backend.service.stats_history): one row per
step as the live view is given its status, bounded by decimation, saved beside the map files,
and taken back by a run rebuilt from its log."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from backend.service import snapshots
from backend.service.config import ServiceSettings
from backend.service.live_view import Cursor
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.stats_history import (
    FIGURES,
    HISTORY_FILE,
    MAX_ROWS,
    HistoryFileError,
    StatsHistory,
    history_from_trajectory,
    read_history,
)
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue
from backend.slam.grid_map import OccupancyGrid

NAN = math.nan


def stats(step: int, **overrides: object) -> dict[str, object]:
    """Figures as SessionRun.stats() makes them (NaN where unknown)."""
    return {
        "steps": step + 1,
        "robot_time_s": 0.5 * step,
        "position_error_m": 0.01 * step,
        "effective_sample_size": 20.0 - step % 7,
        "coverage": min(1.0, 0.01 * step),
        "scans_per_s": 40.0 if step else NAN,
        "known_area_m2": 0.1 * step,
        "particles": 20,
        **overrides,
    }


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings(snapshot_interval_s=60))


def arena(manager: SessionManager, **overrides: object) -> Session:
    config = SessionConfig(world_id="arena", particles=20, max_steps=100, seed=3)
    return manager.create(SessionConfig(**{**config.to_json(), **overrides}))


def test_rows_are_columns_with_null_where_unknown() -> None:
    history = StatsHistory()
    assert history.columns() == {
        "stride": 1,
        "last_step": None,
        "steps": [],
        **{name: [] for name in FIGURES},
        "truth": [],
    }
    assert history.record(0, stats(0), (0.63, 0.48))
    assert history.record(1, stats(1, known_area_m2=7.0), None)
    # A status given again for the newest step replaces its row; an older step's is ignored.
    assert history.record(1, stats(1, position_error_m=0.123456789), None)
    assert not history.record(0, stats(0))
    columns = history.columns()
    assert columns["known_area_m2"] == [0.0, 0.1]
    assert columns["steps"] == [0, 1] and columns["last_step"] == 1
    assert columns["scans_per_s"] == [None, 40.0]
    assert columns["position_error_m"] == [0.0, 0.1235]  # kept to 0.1 mm
    assert columns["truth"] == [[0.63, 0.48], None]
    # Off the simulator the stats have no position error or coverage: null, as NaN is.
    history.record(2, {"steps": 3, "robot_time_s": 1.0, "effective_sample_size": 3.5})
    assert history.columns(since=1)["position_error_m"] == [None]
    assert history.columns(since=1)["coverage"] == [None]
    assert history.columns(since=1)["effective_sample_size"] == [3.5]
    assert history.columns(since=5)["steps"] == [] and history.columns(since=5)["last_step"] == 2
    assert history.columns(until=0)["steps"] == [0]


def test_a_long_run_is_thinned_to_every_other_step_and_keeps_its_newest() -> None:
    history = StatsHistory(max_rows=10)
    for step in range(10):
        history.record(step, stats(step))
    assert len(history) == 10 and history.stride == 1
    history.record(10, stats(10))  # one more than the bound: every other row goes
    assert history.stride == 2
    assert history.columns()["steps"] == [0, 2, 4, 6, 8, 10]
    history.record(11, stats(11))  # off the stride: kept only while it is the newest
    assert history.columns()["steps"] == [0, 2, 4, 6, 8, 10, 11]
    history.record(12, stats(12))
    assert history.columns()["steps"] == [0, 2, 4, 6, 8, 10, 12]
    for step in range(13, 1000):
        history.record(step, stats(step))
        assert len(history) <= 10
    steps = history.columns()["steps"]
    assert steps[-1] == 999 and history.last_step == 999
    assert all(step % history.stride == 0 for step in steps[:-1])
    assert history.stride == 128 and len(steps) >= 5
    # The rows kept are the figures of their own steps.
    columns = history.columns()
    assert columns["robot_time_s"] == [0.5 * step for step in steps]


def test_the_service_bound_keeps_a_100000_step_session_small() -> None:
    history = StatsHistory()
    assert history.max_rows == MAX_ROWS == 20_000
    row = stats(1)
    for step in range(100_000):
        history.record(step, row)
    assert history.stride == 8 and len(history) == 12_501 and history.last_step == 99_999


def test_json_round_trip_and_broken_files(tmp_path: Path) -> None:
    history = StatsHistory(max_rows=6)
    for step in range(9):
        history.record(step, stats(step), (0.1 * step, -0.2) if step % 2 else None)
    data = history.to_json(until=6)
    document = json.loads(data)
    assert document["format"] == "ev3slam-stats-history" and document["version"] == 1
    again = StatsHistory.from_json(data)
    assert again.columns() == history.columns(until=6) | {"last_step": 6}
    assert again.stride == history.stride == 2 and again.max_rows == 6
    for junk in (b"", b"[]", b'{"format": "other"}', b"\xff\xfe"):
        with pytest.raises(HistoryFileError):
            StatsHistory.from_json(junk)
    cut = json.loads(data)
    cut["coverage"] = cut["coverage"][:-1]
    with pytest.raises(HistoryFileError, match="line up"):
        StatsHistory.from_json(json.dumps(cut))
    assert read_history(tmp_path) is None  # no file
    (tmp_path / HISTORY_FILE).write_text("{")
    assert read_history(tmp_path) is None  # a broken one


def test_a_rebuilt_run_takes_back_what_was_saved(tmp_path: Path) -> None:
    saved = StatsHistory()
    for step in range(6):
        saved.record(step, stats(step, coverage=0.5))
    (tmp_path / HISTORY_FILE).write_bytes(saved.to_json())
    # The rebuild replays the same steps: same times and sample sizes, no scans per second,
    # coverage where the rebuild measured it.
    rebuilt = StatsHistory()
    for step in range(3):
        rebuilt.record(step, stats(step, scans_per_s=NAN, coverage=0.1))
    rebuilt.adopt_saved(tmp_path)
    for step in range(3, 8):
        rebuilt.record(step, stats(step, scans_per_s=NAN, coverage=0.1))
    rebuilt.record(8, stats(8, coverage=0.1))  # the run carries on at its own pace
    columns = rebuilt.columns()
    assert columns["scans_per_s"] == [None, 40.0, 40.0, 40.0, 40.0, 40.0, None, None, 40.0]
    assert columns["coverage"] == [0.5] * 6 + [0.1] * 3
    # Another run (a reset, other times) keeps its own figures.
    other = StatsHistory()
    other.adopt_saved(tmp_path)
    other.record(0, stats(0, scans_per_s=NAN, robot_time_s=9.0))
    other.record(1, stats(1, scans_per_s=NAN, effective_sample_size=1.0))
    assert other.columns()["robot_time_s"] == [9.0, 0.5]
    assert other.columns()["effective_sample_size"] == [20.0, 1.0]
    assert other.columns()["scans_per_s"] == [None, None]


def test_a_trajectory_alone_gives_steps_and_times() -> None:
    history = history_from_trajectory([(0.0, 1, 2, 0), (0.5, 1, 2, 0), (1.25, 1, 2, 0)])
    columns = history.columns()
    assert columns["steps"] == [0, 1, 2] and columns["robot_time_s"] == [0.0, 0.5, 1.25]
    assert columns["effective_sample_size"] == [None] * 3


def test_the_live_view_records_one_row_per_step_of_a_session(manager: SessionManager) -> None:
    session = arena(manager)
    assert session.view.history.columns()["steps"] == []
    for _ in range(6):
        session.step_blocking()
        session.view.set_status(session.state, session.stats())  # more statuses: no new rows
    history = session.view.history
    columns = history.columns()
    assert columns["steps"] == list(range(6))
    last = session.stats()
    assert columns["effective_sample_size"][-1] == pytest.approx(
        last["effective_sample_size"], abs=0.005
    )
    assert columns["robot_time_s"][-1] == pytest.approx(last["robot_time_s"], abs=5e-4)
    assert columns["position_error_m"][-1] == pytest.approx(last["position_error_m"], abs=5e-5)
    assert columns["known_area_m2"][-1] == pytest.approx(last["known_area_m2"], abs=5e-5)
    assert all(value is not None for value in columns["coverage"])
    assert all(value is not None for value in columns["scans_per_s"][1:])
    assert all(xy is not None for xy in columns["truth"])
    # The view adds the best path's pose at each step, as the path stands now.
    with_poses = session.view.history_columns(since=3)
    assert with_poses["steps"] == [4, 5]
    changes = session.view.changes_since(Cursor())
    assert changes is not None and changes.latest is not None
    pose = changes.latest.best_pose
    assert with_poses["pose"][-1] == pytest.approx(list(pose), abs=1e-4)

    session.reset_blocking()  # a new run: a new history
    assert session.view.history.columns()["steps"] == []
    session.step_blocking()
    assert session.view.history.columns()["steps"] == [0]


def test_the_snapshot_saves_the_history_up_to_its_step(tmp_path: Path) -> None:
    history = StatsHistory()
    for step in range(5):
        history.record(step, stats(step))
    grid = OccupancyGrid(np.zeros((4, 4), np.float32), (0.0, 0.0), 0.05, 1.0, -1.0)
    # The snapshot was read at step 2 (3 steps); the run went on while it was saved.
    snapshots.write_snapshot(tmp_path, grid, {"steps": 3}, with_quadtree=False, history=history)
    saved = read_history(tmp_path)
    assert saved is not None and saved.columns()["steps"] == [0, 1, 2]
    assert HISTORY_FILE not in snapshots.MAP_FILES  # not a download, not in the zip
