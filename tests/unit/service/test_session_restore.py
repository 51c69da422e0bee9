"""Sessions carry on after a restart: rebuilt from their logs, they come back paused at their
step, append to the same log, and map what a replay of that whole log maps. Each restart
is a new SessionManager over the same data directory (a real SQLite file)."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import replace
from pathlib import Path

import pytest

from backend.cli import main as cli
from backend.logs.jsonl import read_jsonl_log
from backend.service.config import ServiceSettings
from backend.service.errors import ServiceError
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_restore import cut_off_partial_line
from backend.service.session_run import SessionConfig
from backend.service.session_state import SessionState
from backend.service.storage import SessionRecord, Storage, new_id
from backend.service.worlds import WorldCatalogue
from backend.slam.observation import Observation

MAP_FILES = ("map.pgm", "map.yaml", "map.png", "map.npy", "map_quadtree.pickle", "trajectory.csv")
LIMIT_S = 60.0  # a rebuild of a few steps that takes longer than this is stuck


def open_manager(data_dir: Path) -> SessionManager:
    storage = Storage(data_dir)
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings(snapshot_interval_s=60))


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"


@pytest.fixture
def manager(data_dir: Path) -> SessionManager:
    return open_manager(data_dir)


def wall_follower(manager: SessionManager, **overrides: object) -> Session:
    config = SessionConfig(
        world_id="arena", policy="wall-follow", particles=20, max_steps=100_000, seed=3
    )
    return manager.create(SessionConfig(**{**config.to_json(), **overrides}))


async def step(session: Session, times: int) -> None:
    """``times`` step controls, each with its final snapshot in place."""
    for _ in range(times):
        await session.step()
    await session.map_files_ready()


def crash(manager: SessionManager, session: Session, state: SessionState) -> None:
    """Leave the session as a kill -9 would: stored ``state``, files as they are."""
    manager.storage.update_session(session.id, state=state)
    session.close()  # only releases the log's file handle; storage is not told


def restart(data_dir: Path, session_id: str) -> tuple[SessionManager, Session]:
    manager = open_manager(data_dir)
    session = manager.get(session_id)
    assert session is not None, "the session did not come back live"
    assert session.wait_rebuilt(LIMIT_S)
    return manager, session


def logged(log: Path) -> list[Observation]:
    return list(read_jsonl_log(log).steps)


def step_lines(log: Path) -> list[str]:
    return log.read_text(encoding="utf-8").splitlines()[1:]


def offline_export(log: Path, out: Path, session: Session) -> dict[str, bytes]:
    """What ``python -m backend slam`` writes for the log, with the session's settings."""
    config = session.config
    assert cli(["slam", str(log), "--out", str(out), "--particles", str(config.particles),
                "--seed", str(config.seed)]) == 0  # fmt: skip
    return {name: (out / name).read_bytes() for name in MAP_FILES}


def map_files(manager: SessionManager, session: Session) -> dict[str, bytes]:
    folder = manager.storage.session_map_dir(session.id)
    return {name: (folder / name).read_bytes() for name in MAP_FILES}


def test_a_running_session_cut_mid_line_carries_on_and_maps_as_its_whole_log(
    manager: SessionManager, data_dir: Path, tmp_path: Path
) -> None:
    session = wall_follower(manager)
    asyncio.run(step(session, 12))
    log = manager.storage.session_log_path(session.id)
    before, lines_before = logged(log), step_lines(log)
    with log.open("a", encoding="utf-8") as stream:  # the write the crash cut short
        stream.write('{"type": "step", "t": 61.2, "odom": [0.41, ')
    crash(manager, session, SessionState.RUNNING)

    manager, restored = restart(data_dir, session.id)
    assert (restored.state, restored.steps) == ("paused", 12)
    assert restored.error is not None
    assert "server stopped while this session was running" in restored.error
    assert "rebuilt from its log at step 12" in restored.error
    text = log.read_text(encoding="utf-8")
    assert text.endswith("}\n") and len(text.splitlines()) == 1 + 12  # the cut line is gone
    stored = manager.storage.get_session(session.id)
    assert stored is not None
    assert (stored.state, stored.steps, stored.error) == ("paused", 12, restored.error)
    # The rebuilt engine is the live one: its saved map is the offline replay of the log.
    assert map_files(manager, restored) == offline_export(log, tmp_path / "replay12", restored)

    asyncio.run(step(restored, 5))
    assert (restored.steps, restored.error) == (17, None)  # carrying on clears the note
    after = logged(log)
    assert len(after) == 17 and step_lines(log)[:12] == lines_before  # the same log, appended
    resumed = after[12]
    # The robot stands where the last logged scan was taken; odometry and clock go on.
    assert resumed.truth == before[-1].truth and resumed.odom == before[-1].odom
    assert resumed.t > before[-1].t
    assert after[13].odom != resumed.odom  # and the new policy drives it on
    assert map_files(manager, restored) == offline_export(log, tmp_path / "replay17", restored)


def test_a_paused_session_comes_back_paused_at_its_step_and_start_continues(
    manager: SessionManager, data_dir: Path
) -> None:
    session = wall_follower(manager)
    asyncio.run(step(session, 6))
    crash(manager, session, SessionState.PAUSED)

    manager, restored = restart(data_dir, session.id)
    assert (restored.state, restored.steps) == ("paused", 6)
    assert restored.error is not None and "was paused" in restored.error
    listed = {record.id: live for record, live in manager.list()}
    assert listed[session.id] is restored  # live: the controls reach it

    async def carry_on() -> None:
        await manager.control(session.id, "start")
        while restored.steps < 10:
            await asyncio.sleep(0.005)
        await manager.control(session.id, "pause")
        await restored.map_files_ready()

    asyncio.run(carry_on())
    assert restored.state == "paused" and restored.steps >= 10 and restored.error is None
    log = manager.storage.session_log_path(session.id)
    assert len(logged(log)) == restored.steps


def test_a_replay_comes_back_at_its_step_and_plays_on_from_there(
    manager: SessionManager, data_dir: Path
) -> None:
    recorded = wall_follower(manager)
    asyncio.run(step(recorded, 8))
    replay = manager.create(SessionConfig(log_id=recorded.id, particles=20, seed=3))
    asyncio.run(step(replay, 3))
    crash(manager, replay, SessionState.RUNNING)

    manager, restored = restart(data_dir, replay.id)
    assert (restored.state, restored.steps) == ("paused", 3)
    asyncio.run(step(restored, 2))
    source = step_lines(manager.storage.session_log_path(recorded.id))
    played = step_lines(manager.storage.session_log_path(replay.id))
    assert played == source[:5]  # no step played twice, none skipped


def test_a_created_session_comes_back_created(manager: SessionManager, data_dir: Path) -> None:
    session = wall_follower(manager)
    session.close()
    manager, restored = restart(data_dir, session.id)
    assert (restored.state, restored.steps, restored.error) == ("created", 0, None)


def test_a_finished_session_stays_finished(manager: SessionManager, data_dir: Path) -> None:
    session = wall_follower(manager, max_steps=3)
    asyncio.run(step(session, 3))
    assert session.state == "finished"
    log = manager.storage.session_log_path(session.id)
    recorded = log.read_bytes()
    session.close()

    manager = open_manager(data_dir)
    assert manager.get(session.id) is None  # listed from storage, not rebuilt
    record, live = manager.record(session.id)
    assert live is None
    assert (record.state, record.finish_reason, record.steps) == ("finished", "step limit", 3)
    assert log.read_bytes() == recorded


def test_a_session_that_had_reached_its_step_limit_finishes_when_rebuilt(
    manager: SessionManager, data_dir: Path
) -> None:
    session = wall_follower(manager, max_steps=4)
    asyncio.run(step(session, 3))
    session.step_blocking()  # the fourth ends the run; the crash below loses that record
    crash(manager, session, SessionState.RUNNING)
    manager, restored = restart(data_dir, session.id)
    assert (restored.state, restored.steps, restored.stats()["finish_reason"]) == (
        "finished",
        4,
        "step limit",
    )


def test_an_ev3_session_ends_saying_it_cannot_reconnect(
    manager: SessionManager, data_dir: Path
) -> None:
    config = SessionConfig(source="ev3", ev3_host="192.168.0.7", ev3_port=5757, policy="explore")
    session_id = new_id()
    now = time.time()
    stored = SessionRecord(
        id=session_id,
        world_id=None,
        log_id=None,
        settings=config.to_json(),
        state=SessionState.RUNNING,
        steps=7,
        stats={},
        error=None,
        snapshot_at=None,
        created=now,
        updated=now,
    )
    manager.storage.add_session(stored)  # as the server stored it before it was killed
    manager = open_manager(data_dir)
    record, live = manager.record(session_id)
    assert live is None and record.state == "failed" and record.error is not None
    assert "server stopped while this session was running" in record.error
    assert "EV3" in record.error and "token" in record.error
    assert "Create a new session" in record.error
    with pytest.raises(ServiceError) as refused:
        asyncio.run(manager.control(session_id, "start"))
    assert refused.value.status == 409


def test_a_session_whose_world_is_gone_ends_saying_so(
    manager: SessionManager, data_dir: Path
) -> None:
    session = wall_follower(manager)
    session.close()
    settings = {**session.record().settings, "world_id": "gone"}  # an uploaded world deleted
    stored = replace(session.record(), settings=settings, state=SessionState.PAUSED)
    manager.storage.delete_session(session.id)
    manager.storage.add_session(stored)
    manager = open_manager(data_dir)
    record, live = manager.record(session.id)
    assert live is None and record.state == "failed"
    assert record.error is not None and "its world 'gone' is gone" in record.error


def test_a_log_that_cannot_be_replayed_fails_the_session_with_its_line(
    manager: SessionManager, data_dir: Path
) -> None:
    session = wall_follower(manager)
    asyncio.run(step(session, 2))
    log = manager.storage.session_log_path(session.id)
    with log.open("a", encoding="utf-8") as stream:
        stream.write("not a step\n")
    crash(manager, session, SessionState.RUNNING)
    manager, restored = restart(data_dir, session.id)
    assert restored.state == "failed" and restored.error is not None
    assert "could not be rebuilt from its log" in restored.error and "line 4" in restored.error
    stored = manager.storage.get_session(session.id)
    assert stored is not None and (stored.state, stored.error) == ("failed", restored.error)


def test_cutting_off_a_partial_line_keeps_whole_lines_and_completes_a_whole_step(
    tmp_path: Path,
) -> None:
    log = tmp_path / "log.jsonl"
    step_line = json.dumps({"type": "step", "t": 1.0})
    log.write_text(f"header\n{step_line}\n{step_line[:9]}", encoding="utf-8")
    cut_off_partial_line(log)
    assert log.read_text(encoding="utf-8") == f"header\n{step_line}\n"
    cut_off_partial_line(log)  # a whole log stays as it is
    assert log.read_text(encoding="utf-8") == f"header\n{step_line}\n"
    log.write_text(f"header\n{step_line}", encoding="utf-8")  # only the newline was lost
    cut_off_partial_line(log)
    assert log.read_text(encoding="utf-8") == f"header\n{step_line}\n"
    log.write_text('{"type": "hea', encoding="utf-8")  # the header itself was cut
    cut_off_partial_line(log)
    assert log.read_bytes() == b""
