import sqlite3
import threading
from pathlib import Path

import pytest

from backend.service.session_state import FinishReason, SessionState
from backend.service.storage import (
    DB_NAME,
    SCHEMA_VERSION,
    SessionRecord,
    Storage,
    WorldRecord,
    is_valid_id,
    new_id,
)


def _session(session_id: str, state: str = "created") -> SessionRecord:
    return SessionRecord(
        id=session_id,
        world_id="arena",
        log_id=None,
        settings={"particles": 30},
        state=state,
        steps=0,
        stats={},
        error=None,
        snapshot_at=None,
        created=1.0,
        updated=1.0,
    )


def test_schema_is_versioned_and_in_wal_mode(tmp_path: Path) -> None:
    Storage(tmp_path).close()
    db = sqlite3.connect(tmp_path / DB_NAME)
    assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"worlds", "sessions", "logs"} <= tables


def test_refuses_a_database_from_a_newer_version(tmp_path: Path) -> None:
    Storage(tmp_path).close()
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.commit()
    db.close()
    with pytest.raises(RuntimeError, match="schema version"):
        Storage(tmp_path)


def test_sessions_and_worlds_survive_reopening(tmp_path: Path) -> None:
    storage = Storage(tmp_path)
    world_id, session_id = new_id(), new_id()
    storage.add_world(WorldRecord(world_id, "maze", "uploaded", 0.02, (0.5, 0.5, 1.0), 3.0))
    storage.add_session(_session(session_id))
    storage.update_session(
        session_id, state="running", steps=12, stats={"ess": 4.5}, snapshot_at=9.0
    )
    storage.close()

    again = Storage(tmp_path)
    assert again.get_world(world_id) == WorldRecord(
        world_id, "maze", "uploaded", 0.02, (0.5, 0.5, 1.0), 3.0
    )
    record = again.get_session(session_id)
    assert record is not None
    assert (record.state, record.steps, record.stats, record.snapshot_at) == (
        "running",
        12,
        {"ess": 4.5},
        9.0,
    )
    assert record.settings == {"particles": 30}
    assert [r.id for r in again.list_sessions()] == [session_id]
    again.delete_session(session_id)
    assert again.get_session(session_id) is None


def test_concurrent_writers_from_threads(tmp_path: Path) -> None:
    storage = Storage(tmp_path)
    ids = [new_id() for _ in range(40)]
    threads = [threading.Thread(target=storage.add_session, args=(_session(i),)) for i in ids]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(r.id for r in storage.list_sessions()) == sorted(ids)


def test_paths_accept_only_generated_ids(tmp_path: Path) -> None:
    storage = Storage(tmp_path)
    assert is_valid_id(new_id())
    for bad in ("../etc/passwd", "arena", "A" * 32, "", "0" * 31 + "/"):
        with pytest.raises(ValueError):
            storage.session_dir(bad)
        with pytest.raises(ValueError):
            storage.world_image_path(bad)


def test_the_finish_reason_goes_with_the_state(tmp_path: Path) -> None:
    storage = Storage(tmp_path)
    session_id = new_id()
    storage.add_session(_session(session_id))
    storage.update_session(
        session_id, state=SessionState.FINISHED, finish_reason=FinishReason.EXPLORED
    )
    record = storage.get_session(session_id)
    assert record is not None and (record.state, record.finish_reason) == ("finished", "explored")
    storage.update_session(session_id, steps=3)  # no state given: the reason stays
    record = storage.get_session(session_id)
    assert record is not None and record.finish_reason == "explored"
    storage.update_session(session_id, state=SessionState.CREATED)  # a reset clears it
    record = storage.get_session(session_id)
    assert record is not None and record.finish_reason is None


def test_a_version_1_database_is_migrated_and_keeps_its_sessions(tmp_path: Path) -> None:
    session_id = new_id()
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.executescript(
        """
        CREATE TABLE worlds (id TEXT PRIMARY KEY, name TEXT NOT NULL, source TEXT NOT NULL,
            resolution_m REAL NOT NULL, start_json TEXT NOT NULL, created REAL NOT NULL);
        CREATE TABLE logs (id TEXT PRIMARY KEY, name TEXT NOT NULL,
            size_bytes INTEGER NOT NULL, created REAL NOT NULL);
        CREATE TABLE sessions (id TEXT PRIMARY KEY, world_id TEXT, log_id TEXT,
            settings_json TEXT NOT NULL, state TEXT NOT NULL, steps INTEGER NOT NULL DEFAULT 0,
            stats_json TEXT NOT NULL DEFAULT '{}', error TEXT, snapshot_at REAL,
            created REAL NOT NULL, updated REAL NOT NULL);
        PRAGMA user_version = 1;
        """
    )
    db.execute(
        "INSERT INTO sessions VALUES (?, 'arena', NULL, '{}', 'finished', 40, '{}', NULL, 5.0, 1.0, 2.0)",
        (session_id,),
    )
    db.commit()
    db.close()

    storage = Storage(tmp_path)
    record = storage.get_session(session_id)
    assert record is not None and (record.state, record.steps) == ("finished", 40)
    assert record.finish_reason is None  # finished before reasons were kept
    storage.close()
    db = sqlite3.connect(tmp_path / DB_NAME)
    assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 2


def test_a_row_stored_with_the_old_log_ended_reason_still_loads(tmp_path: Path) -> None:
    session_id = new_id()
    storage = Storage(tmp_path)
    storage.add_session(_session(session_id))
    storage.close()
    db = sqlite3.connect(tmp_path / DB_NAME)  # as an older version wrote a replay's end
    db.execute(
        "UPDATE sessions SET state = 'finished', finish_reason = 'log ended', "
        """stats_json = '{"steps": 6, "finish_reason": "log ended"}' WHERE id = ?""",
        (session_id,),
    )
    db.commit()
    db.close()

    storage = Storage(tmp_path)
    record = storage.get_session(session_id)
    assert record is not None and record.finish_reason is FinishReason.LOG_ENDED
    assert record.finish_reason == "end of log" and record.stats["finish_reason"] == "end of log"
    assert [r.finish_reason for r in storage.list_sessions()] == [FinishReason.LOG_ENDED]
    storage.update_session(
        session_id, state=SessionState.FINISHED, finish_reason=record.finish_reason
    )
    raw = sqlite3.connect(tmp_path / DB_NAME).execute("SELECT finish_reason FROM sessions")
    assert raw.fetchone()[0] == "end of log"  # written again under today's name
