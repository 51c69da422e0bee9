"""Creates, lists, controls and deletes sessions; enforces the limits; restores them at start-up.

Live sessions are in memory. Every session is also a row in storage, so after
a crash (or a restart) the catalogue is rebuilt from there: sessions that were
running or paused carry on, paused and rebuilt from their logs (``session_restore``);
those that cannot (EV3 sessions, whose token is never stored) are listed as failed
with a message that the server stopped, and their last snapshot still downloads.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import shutil
import time
from collections.abc import Hashable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from backend.explore.registry import POLICY_NAMES, make_policy
from backend.links.base import LinkError
from backend.links.ev3_link import DEFAULT_AGENT_PORT, ChannelTiming, EV3Link
from backend.links.replay_link import ReplayLink
from backend.links.sim_link import open_sim_link
from backend.logs.base import LogFormatError
from backend.logs.open_log import open_log
from backend.service import session_worker
from backend.service.config import ServiceSettings
from backend.service.disk_space import DiskFullError, is_disk_full
from backend.service.errors import ControlError, ServiceError
from backend.service.robot_targets import RobotTarget, RobotTargets
from backend.service.session import Session
from backend.service.session_restore import ended_note
from backend.service.session_run import SessionConfig, Source, SourceFactory
from backend.service.session_state import SessionState
from backend.service.storage import LogRecord, SessionRecord, Storage, is_valid_id, new_id
from backend.service.thumbnails import (
    Thumbnail,
    Thumbnails,
    classes_of_matrix,
    classes_of_tiles,
    classes_of_walls,
    thumbnail_png,
)
from backend.service.worlds import WorldCatalogue
from backend.sim.sensors import SENSOR_KINDS
from backend.sim.world import World
from backend.slam.settings import MODES

log = logging.getLogger(__name__)

CONTROL_ACTIONS = ("start", "pause", "step", "stop", "reset")
STEERING_ACTIONS = ("speed", "teleop", "go_to", "cancel_goal")


class SessionManager:
    """The catalogue of sessions, live and stored."""

    def __init__(self, storage: Storage, worlds: WorldCatalogue, settings: ServiceSettings) -> None:
        self.storage = storage
        self.worlds = worlds
        self.settings = settings
        self.robot_targets = RobotTargets(settings.ev3_networks)  # where EV3 sessions may connect
        self.thumbnails = Thumbnails()  # the sessions panel's pictures, made again on change
        self._live: dict[str, Session] = {}
        # Steps and snapshots of running sessions: one worker each, plus some for controls of
        # paused ones, so that a slow robot never waits behind asyncio's small default pool.
        self._workers = ThreadPoolExecutor(
            max_workers=settings.max_running_sessions + 4, thread_name_prefix="session"
        )
        if settings.session_processes:
            session_worker.prestart()
        self._restore()

    def _restore(self) -> None:
        """Sessions that were active when the server went down carry on: running, paused and
        disconnected ones come back paused and are rebuilt from their logs one at a time in a
        worker, so that the server answers at once (their steps wait for it); created ones
        come back created. EV3 sessions, and any whose world or replayed log is gone, end:
        failed, saying why (their files stay)."""
        # One at a time: a restart with many sessions must not take every session worker.
        self._rebuilds = ThreadPoolExecutor(max_workers=1, thread_name_prefix="restore")
        for record in self.storage.list_sessions():
            if not record.state.active:
                continue
            config = SessionConfig.from_json(record.settings)
            if config.source == "ev3":
                why = "an EV3 session cannot reconnect by itself (its token is never stored)"
            else:
                try:
                    self._live[record.id] = self._reopen(record, config)
                    continue
                except Exception as error:  # a stored session must not keep the server down
                    log.warning("session %s cannot carry on", record.id, exc_info=True)
                    why = f"it cannot carry on: {_restore_problem(error, config)}"
            self.storage.update_session(
                record.id,
                state=SessionState.FAILED,
                error=ended_note(record.state, why, record.snapshot_at),
            )

    def _reopen(self, record: SessionRecord, config: SessionConfig) -> Session:
        """A stored active session live again, its source opened anew (see ``_restore``)."""
        if config.world_id is not None:
            opener = self._sim_opener(config)
        elif config.log_id is not None:
            opener = self._replay_opener(config.log_id)
        else:
            raise ValueError("the session has neither a world nor a log")
        carries_on = record.state is not SessionState.CREATED
        session = Session(
            record.id,
            config,
            opener,
            self.storage,
            snapshot_interval_s=self.settings.snapshot_interval_s,
            created=record.created,
            executor=self._workers,
            restored=record if carries_on else None,
            idle_pause_s=self.settings.idle_pause_s,
            worker_process=self.settings.session_processes,
        )
        if carries_on:
            self.storage.update_session(record.id, state=session.state, error=session.error)
            self._rebuilds.submit(session.rebuild_blocking)
        return session

    # ----------------------------------------------------------------- create

    def create(self, config: SessionConfig, *, ev3_token: str | None = None) -> Session:
        """Check the request against the limits and open its source; ServiceError if refused."""
        self._check_bounds(config)
        self._check_open_sessions()
        self.storage.check_room("session")
        session_id = new_id()
        holder: list[Session] = []
        connecting: contextlib.AbstractContextManager[None] = contextlib.nullcontext()
        if config.source == "ev3":
            if config.world_id is not None or config.log_id is not None:
                raise ServiceError(
                    422, "an EV3 session takes host, port and token, not world_id or log_id"
                )
            if not config.ev3_host or not ev3_token:
                raise ServiceError(422, "an EV3 session needs host (the brick's address) and token")
            if config.policy not in POLICY_NAMES:
                raise ServiceError(
                    422, f"policy must be one of {', '.join(POLICY_NAMES)}, not {config.policy!r}"
                )
            target = self.robot_targets.check(
                config.ev3_host, int(config.ev3_port or DEFAULT_AGENT_PORT)
            )
            # 502/429 for the link's errors, naming a session of ours that holds the agent
            connecting = self.robot_targets.connecting(target, lambda: self._holder_of(target))
            opener = self._ev3_opener(config, ev3_token, holder, target)
        elif config.source == "log" and config.log_id is None:
            raise ServiceError(
                422, "a log session needs log_id (from POST /api/logs, or a session id)"
            )
        elif config.source == "sim" and config.world_id is None and config.log_id is None:
            raise ServiceError(
                422, "give world_id (a world from GET /api/worlds) or log_id (a log to replay)"
            )
        elif config.world_id is not None:
            if config.log_id is not None:
                raise ServiceError(422, "give world_id (simulate) or log_id (replay), not both")
            if not self.worlds.exists(config.world_id):
                raise ServiceError(
                    404, f"no world with id {config.world_id!r}; GET /api/worlds lists them"
                )
            if config.policy not in POLICY_NAMES:
                raise ServiceError(
                    422, f"policy must be one of {', '.join(POLICY_NAMES)}, not {config.policy!r}"
                )
            opener = self._sim_opener(config)
            config = replace(config, source="sim")
        elif config.log_id is not None:
            opener = self._replay_opener(config.log_id)
            config = replace(config, policy=None, source="log")
        else:
            raise ServiceError(
                422, "give world_id (a world from GET /api/worlds) or log_id (a log to replay)"
            )
        try:
            with connecting:
                session = Session(
                    session_id,
                    config,
                    opener,
                    self.storage,
                    snapshot_interval_s=self.settings.snapshot_interval_s,
                    executor=self._workers,
                    idle_pause_s=self.settings.idle_pause_s,
                    worker_process=self.settings.session_processes,
                )
        except LogFormatError as error:
            raise ServiceError(
                422, f"the log cannot be replayed: {error.problem} (line {error.line_number})"
            ) from None
        except ValueError as error:
            raise ServiceError(422, str(error)) from None
        holder.append(session)
        session.may_start = self.check_room_to_start  # before it runs on by itself
        self.storage.add_session(session.record())
        self._live[session_id] = session
        self._retire_ended()
        return session

    def _holder_of(self, target: RobotTarget) -> str | None:
        """The id of an open EV3 session connected to ``target`` (a stopped or ended one has
        let its robot go), for the answer that the agent is busy."""
        for session in self._live.values():
            config = session.config
            if (
                config.source == "ev3"
                and session.state.active
                and config.ev3_host == target.host
                and int(config.ev3_port or DEFAULT_AGENT_PORT) == target.port
            ):
                return session.id
        return None

    def _retire_ended(self) -> None:
        """Keep memory bounded: the oldest ended sessions leave memory (their engines hold
        every scan and map) but stay listed, with their files, as stored sessions."""
        ended = [s for s in self._live.values() if not s.state.active]
        excess = len(self._live) - self.settings.max_live_sessions
        for session in sorted(ended, key=lambda s: s.updated)[: max(0, excess)]:
            self._live.pop(session.id, None)
            session.close(
                "the session ended and was dropped from memory; its results still download"
            )

    def _check_bounds(self, config: SessionConfig) -> None:
        s = self.settings
        if not 1 <= config.particles <= s.max_particles:
            raise ServiceError(
                422, f"particles must be between 1 and {s.max_particles}, not {config.particles}"
            )
        if not 1 <= config.max_steps <= s.max_steps:
            raise ServiceError(
                422, f"max_steps must be between 1 and {s.max_steps}, not {config.max_steps}"
            )
        if config.mode not in MODES:
            raise ServiceError(422, f"mode must be one of {', '.join(MODES)}, not {config.mode!r}")
        if config.sensor not in SENSOR_KINDS:
            raise ServiceError(
                422, f"sensor must be one of {', '.join(SENSOR_KINDS)}, not {config.sensor!r}"
            )
        if not config.speed >= 0:
            raise ServiceError(422, "speed is a real-time factor >= 0 (0: as fast as possible)")

    def _sim_opener(self, config: SessionConfig) -> SourceFactory:
        assert config.world_id is not None and config.policy is not None
        world = self.worlds.load(config.world_id)
        world_id, policy_name = config.world_id, config.policy

        def open_source() -> Source:
            link = open_sim_link(world, sensor_kind=config.sensor, seed=config.seed)
            policy = make_policy(policy_name, link.sensor, link.robot)
            meta = {"source": "sim", "world": world_id, "policy": policy_name}
            return Source(link=link, policy=policy, world=world, world_id=world_id, meta=meta)

        return open_source

    def _ev3_opener(
        self, config: SessionConfig, token: str, holder: list[Session], target: RobotTarget
    ) -> SourceFactory:
        """Connect to an ev3_agent over TCP, at the addresses checked (never resolved again);
        the token stays in this closure, never on disk."""
        host, port = target.host, target.port
        timing = ChannelTiming(connect_timeout_s=self.settings.ev3_connect_timeout_s)
        policy_name = config.policy
        assert policy_name is not None

        def changed(connected: bool, reason: str | None) -> None:
            if holder:
                holder[0].link_changed(connected, reason)

        def open_source() -> Source:
            link = EV3Link(
                host,
                port,
                token,
                on_connection_change=changed,
                addresses=target.addresses,
                timing=timing,
            )
            policy = make_policy(policy_name, link.sensor, link.robot)
            meta = {"source": "ev3", "agent": f"{host}:{port}", "policy": policy_name}
            return Source(link=link, policy=policy, meta=meta, kind="ev3")

        return open_source

    def _replay_opener(self, log_id: str) -> SourceFactory:
        """A log uploaded through /api/logs, or the recording of another session."""
        if is_valid_id(log_id) and self.storage.get_log(log_id) is not None:
            path = self.storage.log_path(log_id)
        elif is_valid_id(log_id) and self.storage.get_session(log_id) is not None:
            path = self.storage.session_log_path(log_id)
        else:
            raise ServiceError(
                404,
                f"no log with id {log_id!r}; upload one with POST /api/logs or use a session id",
            )
        if not path.is_file():
            raise ServiceError(404, f"the log {log_id!r} has no file (it was deleted)")

        def open_source() -> Source:
            log = open_log(path)
            world_id = self._recorded_world_id(log.header.meta)
            return Source(
                link=ReplayLink(log),
                policy=None,
                world=self.worlds.load(world_id) if world_id is not None else None,
                world_id=world_id,
                meta={"source": "replay", "log": log_id},
                kind="replay",
                recorded_start=log.header.start_pose,
                replay_path=path,
            )

        return open_source

    def _recorded_world_id(self, log_meta: dict[str, Any]) -> str | None:
        """The world a simulator log was recorded in, if this server has it (drawn under the map)."""
        world_id = log_meta.get("world")
        if log_meta.get("source") != "sim" or not isinstance(world_id, str):
            return None
        return world_id if self.worlds.exists(world_id) else None

    def add_log(self, data: bytes, name: str) -> str:
        """Store an uploaded log under a new id after checking that every line of it reads."""
        self.storage.check_room("log", len(data))
        log_id = new_id()
        path = self.storage.log_path(log_id)
        try:
            path.write_bytes(data)
        except OSError as error:
            path.unlink(missing_ok=True)
            if is_disk_full(error):
                raise DiskFullError("the log could not be stored") from None
            raise
        try:
            # Every line is read now, so that a broken line is refused with its number at the
            # upload instead of failing the replay halfway through.
            steps = sum(1 for _ in open_log(path).steps)
        except LogFormatError as error:
            path.unlink(missing_ok=True)
            raise ServiceError(
                422, f"not a log this server can replay: {error.problem} (line {error.line_number})"
            ) from None
        except (ValueError, OSError, EOFError) as error:  # e.g. binary junk, a broken gzip
            path.unlink(missing_ok=True)
            raise ServiceError(422, f"not a log this server can replay ({error})") from None
        if steps == 0:
            path.unlink(missing_ok=True)
            raise ServiceError(422, "the log has a header but no steps")
        try:
            self.storage.add_log(LogRecord(log_id, name[:64], len(data), time.time()))
        except DiskFullError:
            path.unlink(missing_ok=True)
            raise
        return log_id

    # ----------------------------------------------------------------- query

    def get(self, session_id: str) -> Session | None:
        return self._live.get(session_id)

    def record(self, session_id: str) -> tuple[SessionRecord, Session | None]:
        """(record, the live session or None) for an id; ServiceError 404 if unknown."""
        session = self._live.get(session_id)
        if session is not None:
            return session.record(), session
        record = self.storage.get_session(session_id)
        if record is None:
            raise ServiceError(
                404, f"no session with id {session_id!r}; GET /api/sessions lists them"
            )
        return record, None

    def list(self) -> list[tuple[SessionRecord, Session | None]]:
        out: list[tuple[SessionRecord, Session | None]] = []
        for record in self.storage.list_sessions():
            session = self._live.get(record.id)
            out.append((session.record(), session) if session is not None else (record, None))
        return out

    def _check_open_sessions(self) -> None:
        """ServiceError 429 when as many sessions are open (not ended) as the settings allow."""
        limit = self.settings.max_open_sessions
        if sum(1 for s in self._live.values() if s.state.active) >= limit:
            raise ServiceError(
                429,
                f"{limit} sessions are open (created, running, paused or disconnected), the "
                "limit; stop or delete one first",
            )

    def check_room_to_start(self) -> None:
        """ServiceError 429 when as many sessions run as the settings allow."""
        limit = self.settings.max_running_sessions
        if sum(1 for s in self._live.values() if s.running) >= limit:
            raise ServiceError(
                429, f"{limit} sessions are running, the limit; pause or stop one first"
            )

    def robot_status(self, session_id: str) -> dict[str, Any]:
        """The EV3's connection, battery and devices (asks the agent); ServiceError otherwise."""
        report = self.live(session_id).source.link.robot_report()
        if report is None:
            raise ServiceError(409, "this session has no robot; only EV3 sessions report one")
        return report

    def live(self, session_id: str) -> Session:
        session = self._live.get(session_id)
        if session is None:
            self.record(session_id)  # 404 if unknown
            raise ServiceError(
                409,
                "this session was restored from storage and cannot be controlled; its results "
                "download as before — create a new session to run again",
            )
        return session

    # ---------------------------------------------------------------- control

    async def control(self, session_id: str, action: str, **options: Any) -> Session:
        """Apply a control; ServiceError (a ControlError among them) if it does not fit."""
        session = self.live(session_id)
        if action == "start":
            if not session.running:
                self.check_room_to_start()
            await session.start()
        elif action == "pause":
            await session.pause()
        elif action == "step":
            await session.step()
        elif action == "stop":
            await session.stop()
        elif action == "reset":
            await session.reset()
        elif action == "speed":
            session.set_speed(_speed(options.get("speed")))
        elif action == "teleop":
            session.teleop(str(options.get("command", "")))
        elif action == "go_to":
            x_m, y_m = _coordinate(options.get("x"), "x"), _coordinate(options.get("y"), "y")
            if session.state.can_start:  # a goal starts the session: within the limit
                self.check_room_to_start()
            await session.go_to(x_m, y_m)
        elif action == "cancel_goal":
            session.cancel_goal()
        else:
            actions = ", ".join((*CONTROL_ACTIONS, *STEERING_ACTIONS))
            raise ServiceError(422, f"unknown action {action!r}; use one of {actions}")
        return session

    def delete_world(self, world_id: str) -> None:
        """Delete an uploaded world; the bundled ones and one that a session runs on stay."""
        if not self.worlds.exists(world_id):
            raise ServiceError(404, f"no world with id {world_id!r}; GET /api/worlds lists them")
        if self.worlds.is_bundled(world_id):
            raise ServiceError(409, f"{world_id!r} is a bundled world; only uploaded ones go")
        using = [
            s.id for s in self._live.values() if s.config.world_id == world_id and s.state.active
        ]
        if using:
            raise ServiceError(
                409, f"session {using[0]} runs on this world; stop or delete it first"
            )
        self.worlds.delete(world_id)

    def delete_log(self, log_id: str) -> None:
        """Delete an uploaded log (sessions that replayed it keep their own recording)."""
        if self.storage.get_log(log_id) is None:
            raise ServiceError(404, f"no uploaded log with id {log_id!r}")
        self.storage.delete_log(log_id)

    async def start_new(self, session_id: str) -> None:
        """Start a session just created to run at once; if it may not (another request took
        the last place meanwhile), delete it: a refused request leaves no session behind."""
        try:
            await self.control(session_id, "start")
        except BaseException:
            await self.delete(session_id)
            raise

    async def delete(self, session_id: str) -> None:
        session = self._live.pop(session_id, None)
        if session is None:
            self.record(session_id)  # 404 if unknown
        else:
            if session.running:
                with contextlib.suppress(ControlError):
                    await session.pause()
            await asyncio.to_thread(session.close)
        self.storage.delete_session(session_id)
        self.thumbnails.forget(session_id)
        shutil.rmtree(self.storage.session_dir(session_id), ignore_errors=True)
        self.storage.reserve.restore()

    async def delete_in_state(self, state: SessionState) -> tuple[str, ...]:
        """Delete every session in ``state``, finished or failed, with its files; the ids
        deleted, oldest first. A session that runs again meanwhile (reset) is not touched."""
        if state.active:
            raise ValueError(f"only ended sessions are deleted in bulk, not {state} ones")
        deleted: list[str] = []
        for record in self.storage.list_sessions():
            session = self._live.get(record.id)
            # Looked at again for each: the deletes before it let other requests in.
            if (session.state if session is not None else record.state) is not state:
                continue
            if session is None and self.storage.get_session(record.id) is None:
                continue  # deleted meanwhile by another request
            await self.delete(record.id)
            deleted.append(record.id)
        return tuple(deleted)

    # ------------------------------------------------------------- thumbnails

    def thumbnail(self, session_id: str) -> Thumbnail:
        """The session's map as a small PNG (``thumbnails``): the live map of a live session,
        the last snapshot's of a stored one; before there is a map, a simulated session's
        world. Made again only when the session has changed. ServiceError 404 for an unknown
        session, or one with nothing to show yet (a replay or an EV3 before its first scan)."""
        session = self._live.get(session_id)
        if session is not None:
            view = session.view
            # The view's seq grows with every change of the map; ``updated`` tells runs apart.
            key: Hashable = (session.updated, session.steps, view.seq, session.snapshot_at)
            world = session.source.world if session.config.source == "sim" else None
            return self.thumbnails.get(
                session_id,
                key,
                lambda: self._thumbnail_png(
                    session_id, session.config.source, view.tiles(), view.tile_size, world, False
                ),
            )
        record, _ = self.record(session_id)  # 404 if unknown
        key = (record.updated, record.steps, record.snapshot_at)

        def render() -> bytes:
            world_id = record.world_id
            world = (
                self.worlds.load(world_id)
                if record.source == "sim" and world_id is not None and self.worlds.exists(world_id)
                else None
            )
            return self._thumbnail_png(session_id, record.source, {}, 0, world, True)

        return self.thumbnails.get(session_id, key, render)

    def _thumbnail_png(
        self,
        session_id: str,
        source: str,
        tiles: dict[tuple[int, int], np.ndarray],
        tile_size: int,
        world: World | None,
        from_snapshot: bool,
    ) -> bytes:
        if tiles:
            return thumbnail_png(classes_of_tiles(tiles, tile_size))
        matrix_file = self.storage.session_map_dir(session_id) / "map.npy"
        if from_snapshot and matrix_file.is_file():
            return thumbnail_png(classes_of_matrix(np.load(matrix_file, allow_pickle=False)))
        if world is not None:
            return thumbnail_png(classes_of_walls(world.occupied))
        what = {"log": "this replay", "ev3": "this EV3 session"}.get(source, "this session")
        raise ServiceError(
            404,
            f"{what} has no map yet, so no thumbnail: it is drawn after the first scan "
            "(start or step the session)",
        )

    async def shutdown(self) -> None:
        """Pause every running session (each writes its final snapshot) and close them all.

        All at once: one by one, the sessions still running would slow down every pause.
        """

        async def stop(session: Session) -> None:
            try:
                if session.running:
                    await session.pause()
                await session.wait_stopped()
            except Exception:  # the others must still stop, and the database close
                log.exception("session %s could not be paused at shutdown", session.id)
            try:
                await asyncio.to_thread(session.close, "the server is stopping")
            except (LinkError, OSError):
                log.warning("session %s: its link did not close cleanly", session.id, exc_info=True)

        await asyncio.gather(*(stop(session) for session in list(self._live.values())))
        self._workers.shutdown(wait=True)
        self.storage.close()


def _restore_problem(error: Exception, config: SessionConfig) -> str:
    """Why a stored session could not be opened again, in words."""
    if isinstance(error, KeyError):  # WorldCatalogue.load
        return f"its world {config.world_id!r} is gone"
    if isinstance(error, ServiceError):
        return error.detail
    return str(error) or type(error).__name__


def _speed(value: object) -> float:
    """The speed control's value: a number (Session.set_speed checks its range)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ControlError(
            422,
            f"the speed action needs a number, the real-time factor (0: fastest); got {value!r}",
        )
    return float(value)


def _coordinate(value: object, name: str) -> float:
    """A goal coordinate: a finite number of metres; ControlError 422 otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ControlError(
            422,
            f"go_to needs x and y, finite numbers of metres in the map frame; {name} is {value!r}",
        )
    return float(value)
