import asyncio
import json
import logging
import math
import time
from pathlib import Path

import numpy as np
import pytest

from backend.links.base import LinkError
from backend.logs.open_log import open_log
from backend.service import snapshots
from backend.service.config import ServiceSettings
from backend.service.errors import ControlError
from backend.service.live_view import Cursor
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(
        storage, WorldCatalogue(storage), ServiceSettings(snapshot_interval_s=0.05)
    )


def arena(manager: SessionManager, **overrides: object) -> Session:
    config = SessionConfig(world_id="arena", particles=20, max_steps=12, seed=3)
    for key, value in overrides.items():
        config = SessionConfig(**{**config.to_json(), key: value})
    return manager.create(config)


def test_stepping_maps_the_arena_and_reports_stats(manager: SessionManager) -> None:
    session = arena(manager)
    for _ in range(5):
        session.step_blocking()
    assert session.steps == 5
    stats = session.stats()
    assert stats["steps"] == 5
    assert 0 < stats["effective_sample_size"] <= 20
    assert 0 <= stats["position_error_m"] < 0.2
    assert 0 < stats["coverage"] <= 1
    assert stats["scans_per_s"] > 0
    # The live view holds exactly the engine's current map.
    engine_tiles = {(t.tx, t.ty): t.cells for t in session.engine.full_map_tiles()}
    view_tiles = session.view.tiles()
    assert engine_tiles.keys() <= view_tiles.keys()
    for key, cells in view_tiles.items():
        expected = engine_tiles.get(key, np.full_like(cells, 255))
        np.testing.assert_array_equal(cells, expected)


def test_the_step_limit_finishes_the_session(manager: SessionManager) -> None:
    session = arena(manager, max_steps=3)
    for _ in range(5):
        session.step_blocking()
    assert session.state == "finished"
    assert session.steps == 3
    assert session.stats()["finish_reason"] == "step limit"
    assert session.record().finish_reason == "step limit"
    stored = manager.storage.get_session(session.id)
    assert stored is not None and stored.finish_reason == "step limit"


def test_controls_run_pause_step_stop_and_reset(manager: SessionManager) -> None:
    # wall-follow: a run that goes on until stopped (exploring ends the arena in some 25 scans)
    session = arena(manager, max_steps=100_000, policy="wall-follow")

    async def scenario() -> None:
        await session.start()
        assert session.state == "running"
        while session.steps < 3:
            await asyncio.sleep(0.01)
        await session.pause()
        assert session.state == "paused"
        paused_at = session.steps
        await asyncio.sleep(0.05)
        assert session.steps == paused_at  # nothing runs while paused
        await session.step()
        assert session.steps == paused_at + 1
        with pytest.raises(ControlError):
            await session.pause()
        await session.stop()
        assert (session.state, session.stats()["finish_reason"]) == ("finished", "stopped")
        stopped = manager.storage.get_session(session.id)
        assert stopped is not None and stopped.finish_reason == "stopped"
        with pytest.raises(ControlError):
            await session.start()
        await session.reset()
        assert (session.state, session.steps) == ("created", 0)
        assert session.record().finish_reason is None and session.stats()["finish_reason"] is None
        reset = manager.storage.get_session(session.id)
        assert reset is not None and reset.finish_reason is None
        await session.start()
        while session.steps < 2:
            await asyncio.sleep(0.01)
        await session.stop()

    asyncio.run(scenario())
    record = manager.storage.get_session(session.id)
    assert record is not None and record.state == "finished"
    assert record.steps == session.steps >= 2
    assert (manager.storage.session_map_dir(session.id) / "map.pgm").is_file()


async def _run_until_it_ends(session: Session) -> None:
    """Start the session and wait (at most about 5 s) until its run loop has ended."""
    await session.start()
    for _ in range(500):
        if session.state != "running":
            break
        await asyncio.sleep(0.01)
    await session.wait_stopped()


def test_a_run_ends_by_itself_and_writes_its_final_snapshot(manager: SessionManager) -> None:
    session = arena(manager, max_steps=4)

    asyncio.run(_run_until_it_ends(session))
    assert session.state == "finished"
    record = manager.storage.get_session(session.id)
    assert record is not None and (record.state, record.steps) == ("finished", 4)
    assert record.snapshot_at is not None
    rows = (manager.storage.session_map_dir(session.id) / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "t,x,y,theta" and len(rows) == 5


def test_exploring_the_arena_finishes_by_itself_when_it_is_explored(
    manager: SessionManager,
) -> None:
    session = arena(manager, max_steps=300)
    assert session.config.policy == "explore"  # the default for simulated sessions

    asyncio.run(_run_until_it_ends(session))
    assert (session.state, session.error) == ("finished", None)
    assert 0 < session.steps < 300  # no reachable frontier left, long before the limit
    assert session.stats()["finish_reason"] == "explored"
    stored = manager.storage.get_session(session.id)
    assert stored is not None and (stored.state, stored.finish_reason) == ("finished", "explored")
    saved = json.loads((manager.storage.session_map_dir(session.id) / "stats.json").read_text())
    assert saved["finish_reason"] == "explored"
    frame_status = session.view.changes_since(Cursor())
    assert frame_status is not None and frame_status.state == "finished"
    assert frame_status.stats["finish_reason"] == "explored"


def test_speed_paces_by_robot_time(manager: SessionManager) -> None:
    session = arena(manager, max_steps=100, speed=1000.0)  # a step is seconds of robot time

    async def scenario() -> tuple[float, float]:
        started = time.monotonic()
        await session.start()
        while session.steps < 2:  # however loaded the machine is
            await asyncio.sleep(0.01)
        await session.pause()
        return session.last_t, time.monotonic() - started

    robot_time_s, wall_s = asyncio.run(scenario())
    assert robot_time_s <= wall_s * 1000 + 20  # never ahead of wall time x factor (+ one step)


def test_teleop_moves_the_true_pose(manager: SessionManager) -> None:
    session = arena(manager, policy="teleop", max_steps=100)
    link = session.source.link
    start = link.ev3.true_pose  # type: ignore[attr-defined]
    session.step_blocking()
    session.teleop("forward")
    session.teleop("w")  # replaces the forward waiting: one command waits at most
    session.step_blocking()
    session.teleop("w")
    session.step_blocking()
    moved = link.ev3.true_pose  # type: ignore[attr-defined]
    assert math.hypot(moved.x - start.x, moved.y - start.y) == pytest.approx(0.1, abs=0.02)
    session.teleop("left")
    session.teleop("stop")  # drops the queue
    session.step_blocking()
    assert link.ev3.true_pose.theta == pytest.approx(moved.theta, abs=1e-9)  # type: ignore[attr-defined]
    with pytest.raises(ControlError):
        session.teleop("jump")


def test_teleop_run_waits_for_commands(manager: SessionManager) -> None:
    session = arena(manager, policy="teleop", max_steps=100)

    async def scenario() -> None:
        await session.start()
        await asyncio.sleep(0.1)
        assert session.steps == 1  # one scan, then it waits for a command
        session.teleop("forward")
        for _ in range(200):
            if session.steps >= 3:
                break
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.05)
        assert session.steps == 3  # the move, and one scan where it ended
        await session.stop()

    asyncio.run(scenario())


def test_teleop_needs_a_teleop_session(manager: SessionManager) -> None:
    with pytest.raises(ControlError, match="teleop"):
        arena(manager).teleop("forward")


def test_the_session_log_replays_to_the_same_map(manager: SessionManager) -> None:
    live = arena(manager, max_steps=10)
    for _ in range(12):
        live.step_blocking()
    assert live.state == "finished"
    log = open_log(manager.storage.session_log_path(live.id))
    assert log.header.meta["world"] == "arena"
    assert len(list(log.steps)) == 10

    replay = manager.create(SessionConfig(log_id=live.id, particles=20, max_steps=100, seed=3))
    assert replay.config.policy is None
    for _ in range(12):
        replay.step_blocking()
    assert (replay.state, replay.stats()["finish_reason"]) == ("finished", "end of log")
    assert replay.steps == 10
    assert replay.error is None  # the normal end of a replay
    np.testing.assert_array_equal(
        replay.engine.best_map().classes(), live.engine.best_map().classes()
    )


def test_ended_sessions_leave_memory_beyond_the_limit_but_stay_listed(tmp_path: Path) -> None:
    storage = Storage(tmp_path / "data")
    manager = SessionManager(storage, WorldCatalogue(storage), ServiceSettings(max_live_sessions=2))
    first = arena(manager, max_steps=1)
    first.step_blocking()
    assert first.state == "finished"
    second = arena(manager)  # active: never retired
    third = arena(manager)
    assert manager.get(first.id) is None and first.closed
    assert manager.get(second.id) is second and manager.get(third.id) is third
    record, live = manager.record(first.id)
    assert (record.state, record.steps, live) == ("finished", 1, None)
    assert (storage.session_map_dir(first.id) / "map.pgm").is_file()


def test_concurrent_controls_are_taken_one_at_a_time(manager: SessionManager) -> None:
    session = arena(manager, max_steps=100_000)

    async def scenario() -> list[object]:
        await session.start()
        while session.steps < 2:
            await asyncio.sleep(0.01)
        return await asyncio.gather(
            session.pause(), session.stop(), session.step(), session.reset(), return_exceptions=True
        )

    outcomes = asyncio.run(scenario())
    assert [type(o).__name__ for o in outcomes] == [
        "NoneType",
        "NoneType",
        "ControlError",
        "NoneType",
    ]
    assert (session.state, session.steps) == ("created", 0)


class FlakyLink:
    """A robot link that loses the robot in the middle of the second move."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.moves = 0

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    def move(self, distance_m: float) -> None:
        self.moves += 1
        if self.moves == 2:
            raise LinkError("the EV3 stopped answering")
        self.inner.move(distance_m)  # type: ignore[attr-defined]


def test_a_lost_robot_disconnects_the_session_and_it_can_go_on(manager: SessionManager) -> None:
    session = arena(manager, policy="teleop", max_steps=50)
    session.source.link = FlakyLink(session.source.link)  # type: ignore[assignment]
    for _ in range(2):
        session.teleop("forward")  # one command waits at most: one per step
        session.step_blocking()
    assert session.state == "disconnected" and "stopped answering" in (session.error or "")
    assert session.steps == 2  # the scan before the failed move counts
    assert manager.storage.get_session(session.id).state == "disconnected"  # type: ignore[union-attr]

    async def resume() -> None:
        await session.step()

    asyncio.run(resume())
    assert session.state == "paused" and session.steps == 3


def test_a_replay_is_paced_by_the_log_times(manager: SessionManager) -> None:
    live = arena(manager, max_steps=4)
    for _ in range(4):
        live.step_blocking()
    replay = manager.create(SessionConfig(log_id=live.id, particles=20, max_steps=10, seed=3))
    assert replay.step_blocking() == 0.0  # the first step has nothing before it
    assert replay.step_blocking() == pytest.approx(live.engine.best_trajectory()[1, 0], abs=1e-5)


def _tracebacks(caplog: pytest.LogCaptureFixture, session: Session) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.exc_info is not None and session.id in r.getMessage()]


def test_a_failed_step_logs_its_traceback_and_keeps_the_short_message(
    manager: SessionManager, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    session = arena(manager)
    session.step_blocking()

    def broken_update(observation: object) -> None:
        raise TypeError("an engine bug")

    monkeypatch.setattr(session.engine, "update", broken_update)
    with caplog.at_level(logging.ERROR):
        assert session.step_blocking() == 0.0
    assert (session.state, session.error) == ("failed", "TypeError: an engine bug")
    record = manager.storage.get_session(session.id)
    assert record is not None and record.error == "TypeError: an engine bug"
    (logged,) = _tracebacks(caplog, session)
    assert logged.exc_info is not None and logged.exc_info[0] is TypeError


def _fill_the_disk(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every snapshot from now on fails as on a full disk."""

    def full_disk(*args: object, **kwargs: object) -> float:
        raise OSError("No space left on device")

    monkeypatch.setattr(snapshots, "write_snapshot", full_disk)


def test_a_final_map_that_cannot_be_saved_is_logged_and_said(
    manager: SessionManager, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    session = arena(manager, max_steps=1)
    _fill_the_disk(monkeypatch)
    with caplog.at_level(logging.ERROR):
        session.step_blocking()
    assert session.state == "finished"
    assert session.error == "the final map could not be saved: No space left on device"
    (logged,) = _tracebacks(caplog, session)
    assert logged.exc_info is not None and logged.exc_info[0] is OSError


def test_a_failure_in_the_run_loop_fails_the_session_and_is_logged(
    manager: SessionManager, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    session = arena(manager, max_steps=100_000)
    _fill_the_disk(monkeypatch)  # the periodic snapshot fails

    with caplog.at_level(logging.ERROR):
        asyncio.run(_run_until_it_ends(session))
    assert (session.state, session.error) == ("failed", "OSError: No space left on device")
    logged = _tracebacks(caplog, session)
    assert [r.exc_info[0] for r in logged if r.exc_info] == [OSError, OSError]  # loop, snapshot


class ClocklessLink:
    """A link to a robot that keeps its own time, as a real EV3 does."""

    def __init__(self, inner: object) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    @property
    def robot_time_s(self) -> None:
        return None


def test_a_robot_without_a_clock_to_read_is_not_paced(manager: SessionManager) -> None:
    session = arena(manager, max_steps=50)
    assert session.step_blocking() > 0  # the virtual EV3's scan and moves take robot time
    session.source.link = ClocklessLink(session.source.link)  # type: ignore[assignment]
    assert session.step_blocking() == 0.0
    assert (session.state, session.steps) == ("created", 2)
