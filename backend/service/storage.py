"""Where the service keeps what must survive a crash: SQLite for records, files beside it.

Layout of the data directory::

    ev3slam.sqlite3                 worlds, logs and sessions (schema version in user_version)
    worlds/<id>.png, <id>.yaml      uploaded worlds, normalised to black-on-white PNG
    logs/<id>.log                   uploaded logs for replay
    sessions/<id>/log.jsonl         the session's own recording (replayable)
    sessions/<id>/map/*             the last map snapshot (every file written atomically)

Ids are generated here (uuid4 hex); nothing a user names reaches the file system.
SQLite runs in WAL mode with one connection shared under a lock, so request
handlers and session worker threads can all write.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from backend.service.disk_space import RESERVE_FILE, DiskFullError, DiskReserve, is_disk_full
from backend.service.errors import ServiceError
from backend.service.session_state import (
    RENAMED_FINISH_REASONS,
    FinishReason,
    SessionState,
    finish_reason_of,
)

DB_NAME = "ev3slam.sqlite3"
SCHEMA_VERSION = 2

# The first version; a new database gets it, then every migration below.
_SCHEMA = """
CREATE TABLE worlds (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('bundled', 'uploaded')),
    resolution_m REAL NOT NULL,
    start_json TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE logs (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    size_bytes INTEGER NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE sessions (
    id TEXT PRIMARY KEY,
    world_id TEXT,
    log_id TEXT,
    settings_json TEXT NOT NULL,
    state TEXT NOT NULL,
    steps INTEGER NOT NULL DEFAULT 0,
    stats_json TEXT NOT NULL DEFAULT '{}',
    error TEXT,
    snapshot_at REAL,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
"""

# The script that takes a database from the version before to this one.
_MIGRATIONS = {
    2: "ALTER TABLE sessions ADD COLUMN finish_reason TEXT;",  # why a finished session ended
}


def new_id() -> str:
    """A server-generated id, safe as a file name."""
    return uuid.uuid4().hex


def is_valid_id(value: str) -> bool:
    """True for ids this module could have generated (32 lowercase hex digits)."""
    return len(value) == 32 and all(c in "0123456789abcdef" for c in value)


@dataclass(frozen=True)
class WorldRecord:
    id: str
    name: str
    source: str
    resolution_m: float
    start: tuple[float, float, float]
    created: float


@dataclass(frozen=True)
class LogRecord:
    id: str
    name: str
    size_bytes: int
    created: float


SessionSource = Literal["sim", "log", "ev3"]
SESSION_SOURCES: tuple[SessionSource, ...] = ("sim", "log", "ev3")


@dataclass(frozen=True)
class SessionRecord:
    id: str
    world_id: str | None
    log_id: str | None
    settings: dict[str, Any]
    state: SessionState
    steps: int
    stats: dict[str, Any]
    error: str | None
    snapshot_at: float | None
    created: float
    updated: float
    finish_reason: FinishReason | None = None  # set when the state is finished

    @property
    def source(self) -> SessionSource:
        """What the session runs on: "sim", "log" (a replay) or "ev3", as it was created."""
        source = self.settings.get("source")
        for known in SESSION_SOURCES:
            if source == known:
                return known
        return "log" if self.log_id is not None else "sim"  # a record from before sources


class Storage:
    """The SQLite database and the file tree beside it."""

    def __init__(self, data_dir: Path, quota: StorageQuota | None = None) -> None:
        self.data_dir = data_dir
        self.quota = quota if quota is not None else StorageQuota()
        data_dir.mkdir(parents=True, exist_ok=True)
        for folder in ("worlds", "logs", "sessions"):
            (data_dir / folder).mkdir(exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(
            data_dir / DB_NAME, check_same_thread=False, isolation_level=None, timeout=10.0
        )
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._migrate()
        self.reserve = DiskReserve(data_dir)  # room for deletes when the disk is full

    def _write(self, sql: str, parameters: tuple[Any, ...] = ()) -> sqlite3.Cursor:
        """A statement that writes; a full disk releases the reserve and tries once more,
        then says so (507)."""
        try:
            return self._db.execute(sql, parameters)
        except sqlite3.OperationalError as error:
            if not is_disk_full(error):
                raise
            self.reserve.release()
        try:
            return self._db.execute(sql, parameters)
        except sqlite3.OperationalError as error:
            if is_disk_full(error):
                raise DiskFullError("the server could not record the change") from None
            raise

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _migrate(self) -> None:
        with self._lock:
            version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
            if version > SCHEMA_VERSION:
                raise RuntimeError(
                    f"{self.data_dir / DB_NAME} has schema version {version}; this program "
                    f"knows up to {SCHEMA_VERSION} — use a newer version or another --data-dir"
                )
            # One script, one transaction per version: a crash leaves no half schema.
            if version == 0:
                self._db.executescript("BEGIN;" + _SCHEMA + "PRAGMA user_version = 1; COMMIT;")
                version = 1
            for target in range(version + 1, SCHEMA_VERSION + 1):
                self._db.executescript(
                    "BEGIN;" + _MIGRATIONS[target] + f"PRAGMA user_version = {target}; COMMIT;"
                )

    # ------------------------------------------------------------------ paths

    def world_image_path(self, world_id: str) -> Path:
        return self.data_dir / "worlds" / f"{_checked(world_id)}.png"

    def world_yaml_path(self, world_id: str) -> Path:
        return self.data_dir / "worlds" / f"{_checked(world_id)}.yaml"

    def log_path(self, log_id: str) -> Path:
        return self.data_dir / "logs" / f"{_checked(log_id)}.log"

    def session_dir(self, session_id: str) -> Path:
        return self.data_dir / "sessions" / _checked(session_id)

    def session_log_path(self, session_id: str) -> Path:
        return self.session_dir(session_id) / "log.jsonl"

    def session_map_dir(self, session_id: str) -> Path:
        return self.session_dir(session_id) / "map"

    # ----------------------------------------------------------------- worlds

    def add_world(self, record: WorldRecord) -> None:
        with self._lock:
            self._write(
                "INSERT INTO worlds VALUES (?, ?, ?, ?, ?, ?)",
                (
                    record.id,
                    record.name,
                    record.source,
                    record.resolution_m,
                    json.dumps(list(record.start)),
                    record.created,
                ),
            )

    def list_worlds(self) -> list[WorldRecord]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM worlds ORDER BY created, id").fetchall()
        return [_world(row) for row in rows]

    def get_world(self, world_id: str) -> WorldRecord | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM worlds WHERE id = ?", (world_id,)).fetchone()
        return _world(row) if row is not None else None

    # ------------------------------------------------------------------- logs

    def add_log(self, record: LogRecord) -> None:
        with self._lock:
            self._write(
                "INSERT INTO logs VALUES (?, ?, ?, ?)",
                (record.id, record.name, record.size_bytes, record.created),
            )

    def get_log(self, log_id: str) -> LogRecord | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM logs WHERE id = ?", (log_id,)).fetchone()
        if row is None:
            return None
        return LogRecord(row["id"], row["name"], int(row["size_bytes"]), float(row["created"]))

    # --------------------------------------------------------------- sessions

    def add_session(self, record: SessionRecord) -> None:
        row = {
            "id": record.id,
            "world_id": record.world_id,
            "log_id": record.log_id,
            "settings_json": json.dumps(record.settings),
            "state": str(record.state),
            "steps": record.steps,
            "stats_json": json.dumps(record.stats),
            "error": record.error,
            "snapshot_at": record.snapshot_at,
            "created": record.created,
            "updated": record.updated,
            "finish_reason": record.finish_reason,
        }
        with self._lock:
            self._write(
                f"INSERT INTO sessions ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})",
                tuple(row.values()),
            )

    def update_session(
        self,
        session_id: str,
        *,
        state: SessionState | None = None,
        finish_reason: FinishReason | None = None,
        steps: int | None = None,
        stats: dict[str, Any] | None = None,
        error: str | None = None,
        clear_error: bool = False,
        snapshot_at: float | None = None,
    ) -> None:
        """Change the given fields (others stay) and stamp ``updated``.

        ``finish_reason`` goes with the state: a state given without one clears it.
        """
        fields: dict[str, Any] = {"updated": time.time()}
        if state is not None:
            fields["state"] = str(state)
            fields["finish_reason"] = str(finish_reason) if finish_reason is not None else None
        if steps is not None:
            fields["steps"] = steps
        if stats is not None:
            fields["stats_json"] = json.dumps(stats)
        if error is not None or clear_error:
            fields["error"] = error
        if snapshot_at is not None:
            fields["snapshot_at"] = snapshot_at
        assignments = ", ".join(f"{name} = ?" for name in fields)
        with self._lock:
            self._write(
                f"UPDATE sessions SET {assignments} WHERE id = ?", (*fields.values(), session_id)
            )

    def list_sessions(self) -> list[SessionRecord]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM sessions ORDER BY created, id").fetchall()
        return [_session(row) for row in rows]

    def get_session(self, session_id: str) -> SessionRecord | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchone()
        return _session(row) if row is not None else None

    def delete_session(self, session_id: str) -> None:
        with self._lock:
            self._write("DELETE FROM sessions WHERE id = ?", (session_id,))

    # ----------------------------------------------------------- deleting, quota

    def delete_world(self, world_id: str) -> None:
        """The record first (the world is gone for every reader), then its files."""
        with self._lock:
            self._write("DELETE FROM worlds WHERE id = ?", (world_id,))
        self.world_image_path(world_id).unlink(missing_ok=True)
        self.world_yaml_path(world_id).unlink(missing_ok=True)
        self.reserve.restore()

    def delete_log(self, log_id: str) -> None:
        with self._lock:
            self._write("DELETE FROM logs WHERE id = ?", (log_id,))
        self.log_path(log_id).unlink(missing_ok=True)
        self.reserve.restore()

    def count(self, kind: StoredKind) -> int:
        table = {"world": "worlds", "log": "logs", "session": "sessions"}[kind]
        with self._lock:
            return int(self._db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])

    def used_bytes(self) -> int:
        """Bytes of every file in the data directory (the database among them, the reserve
        not). Sessions are deleted meanwhile by other requests: what vanishes is not counted."""
        total = 0
        for folder, _, names in os.walk(self.data_dir):  # a folder gone by now is skipped
            for name in names:
                if name != RESERVE_FILE:
                    with contextlib.suppress(FileNotFoundError):
                        total += os.stat(os.path.join(folder, name)).st_size
        return total

    def check_room(self, kind: StoredKind, incoming_bytes: int = 0) -> None:
        """QuotaError unless one more world, log or session (of ``incoming_bytes``) fits;
        DiskFullError while the disk is full (the reserve is given back, or cannot be made):
        new things must not eat the room kept for deleting old ones."""
        if not self.reserve.restore():
            raise DiskFullError(f"no new {kind} can be stored")
        limit = self.quota.max_count(kind)
        if self.count(kind) >= limit:
            raise QuotaError(
                f"the server keeps at most {limit} {kind}s; delete one first "
                f"(DELETE /api/{kind}s/ID, or in the dashboard)"
            )
        used = self.used_bytes()
        if used + incoming_bytes > self.quota.max_data_bytes:
            raise QuotaError(
                f"the data directory holds {used / 1024**3:.2f} GB of its "
                f"{self.quota.max_data_bytes / 1024**3:.2f} GB; delete sessions, logs or worlds "
                "first"
            )


StoredKind = Literal["world", "log", "session"]


@dataclass(frozen=True)
class StorageQuota:
    """How much the data directory may hold: records of each kind and bytes in all."""

    max_worlds: int = 200
    max_logs: int = 200
    max_sessions: int = 1000  # in every state, live or restored
    max_data_bytes: int = 20 * 1024**3

    def __post_init__(self) -> None:
        if min(self.max_worlds, self.max_logs, self.max_sessions, self.max_data_bytes) < 1:
            raise ValueError("the storage quota's counts and bytes must be at least 1")

    def max_count(self, kind: StoredKind) -> int:
        return {"world": self.max_worlds, "log": self.max_logs, "session": self.max_sessions}[kind]


class QuotaError(ServiceError):
    """507 Insufficient Storage, in words: what is full and what to delete."""

    def __init__(self, detail: str) -> None:
        super().__init__(507, detail)


def _checked(value: str) -> str:
    """Refuse anything but our own ids before it becomes part of a path."""
    if not is_valid_id(value):
        raise ValueError(f"not a storage id: {value!r}")
    return value


def _world(row: sqlite3.Row) -> WorldRecord:
    x, y, theta = json.loads(row["start_json"])
    return WorldRecord(
        row["id"],
        row["name"],
        row["source"],
        float(row["resolution_m"]),
        (float(x), float(y), float(theta)),
        float(row["created"]),
    )


def _session(row: sqlite3.Row) -> SessionRecord:
    # A finish reason stored under its old name ("log ended") reads as today's.
    reason = finish_reason_of(row["finish_reason"]) if row["finish_reason"] else None
    stats = json.loads(row["stats_json"])
    renamed = RENAMED_FINISH_REASONS.get(str(stats.get("finish_reason")))
    if renamed is not None:
        stats["finish_reason"] = str(renamed)
    return SessionRecord(
        id=row["id"],
        world_id=row["world_id"],
        log_id=row["log_id"],
        settings=json.loads(row["settings_json"]),
        state=SessionState(row["state"]),
        steps=int(row["steps"]),
        stats=stats,
        error=row["error"],
        snapshot_at=row["snapshot_at"],
        created=float(row["created"]),
        updated=float(row["updated"]),
        finish_reason=reason,
    )
