"""A session: its state, its controls, and the loop that runs its steps.

The work of a step (the source, the engine, the log, the figures) is a
:class:`~backend.service.session_run.SessionRun`; a reset replaces it with a fresh
one. The session decides when to step: the asynchronous controls (:meth:`start`,
:meth:`pause`, :meth:`step`, :meth:`stop`, :meth:`reset`) run steps and snapshots
in worker threads, so the event loop keeps serving requests and WebSocket viewers
while several sessions compute; :meth:`teleop` and :meth:`go_to` steer the robot.
:meth:`step_blocking`, :meth:`reset_blocking` and :meth:`write_snapshot` are the
synchronous core that tests call directly.

Snapshots are read between steps and saved in the background (``snapshot_jobs``):
pause, step and stop answer without waiting for the map files, which land a moment
later (``snapshot_at`` moves when they are all in place); whatever changes the run
next (a resumed loop, a step, a reset) waits until the snapshot before it has read it.

A session restored after a restart (``restored``) comes back paused and rebuilds its run
from its log in a worker (:meth:`rebuild_blocking`, ``session_restore``); its steps and
resets wait until that is done.

A pause stops the robot's motors. A running session that no WebSocket viewer watches
(``viewer_joined`` / ``viewer_left``) pauses by itself after ``idle_pause_s``, saying so
in ``error`` (:func:`~backend.service.session_state.idle_pause_note`).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any, TypeVar

from backend.explore.go_to import GoTo, GoToSettings
from backend.explore.teleop import TeleopPolicy, command_for_key
from backend.links.base import LinkError
from backend.service import snapshots
from backend.service.disk_space import DiskFullError, is_disk_full
from backend.service.errors import ControlError, ServiceError
from backend.service.frames import nan_to_none
from backend.service.live_view import LiveView
from backend.service.session_restore import ResumedRun, ended_note, rebuilding_note, rebuilt_note
from backend.service.session_run import (
    DISK_FULL_PAUSE,
    SessionConfig,
    SessionRun,
    Source,
    SourceFactory,
)
from backend.service.session_state import FinishReason, SessionState, idle_pause_note
from backend.service.session_worker import RemoteRun, runs_in_worker
from backend.service.snapshot_jobs import Capture, SnapshotJobs
from backend.service.storage import SessionRecord, Storage
from backend.slam.engine import SlamEngine

log = logging.getLogger(__name__)

_T = TypeVar("_T")

# A running session reads its periodic snapshot (the live map, the stats) between two steps;
# it waits at most this share of its time for that, the interval growing if need be.
SNAPSHOT_TIME_SHARE = 0.05
# How long closing a session waits for its snapshots to end: a shutdown must not hang on one.
CLOSE_WAIT_S = 60.0
# Running as fast as possible in a worker process, one request steps for this long: the
# round trip to the worker is paid per batch; pause and snapshots wait at most this much more.
STEP_BATCH_S = 0.03


class Session:
    """One live session; see the module docstring."""

    def __init__(
        self,
        session_id: str,
        config: SessionConfig,
        open_source: SourceFactory,
        storage: Storage,
        *,
        snapshot_interval_s: float = 5.0,
        created: float | None = None,
        executor: Executor | None = None,
        restored: SessionRecord | None = None,
        idle_pause_s: float = 0.0,
        worker_process: bool = False,
    ) -> None:
        """``restored``: the stored record of a session that was active when the server
        stopped; it comes back paused, and :meth:`rebuild_blocking` rebuilds it from its log.
        ``idle_pause_s``: running this long without a viewer pauses it (0: never).
        ``worker_process``: run it in a worker process of its own (``session_worker``), if
        its kind runs there (simulated and replayed sessions, not EV3 or teleop ones)."""
        self.id = session_id
        self.config = config
        self._open_source = open_source
        self._storage = storage
        self.snapshot_interval_s = snapshot_interval_s
        self.created = created if created is not None else time.time()
        self.updated = self.created
        self.state: SessionState = SessionState.CREATED
        self.error: str | None = None
        self.snapshot_at: float | None = None
        self.speed = config.speed
        self._executor = executor  # the manager's session workers; None: asyncio's default pool
        self.closed = False  # deleted (or the server is stopping): viewers disconnect
        self.closed_reason = ""
        self.idle_pause_s = idle_pause_s
        self.in_worker_process = worker_process and runs_in_worker(config)
        self._viewers = 0  # WebSocket viewers attached now
        self._idle_timer: asyncio.TimerHandle | None = None  # the pause when nobody watches
        self._idle_generation = 0  # grows whenever the countdown is stopped or begun again
        self._idle_pausing: set[asyncio.Task[None]] = set()
        self._lock = threading.RLock()  # the engine, the link and the log: one step at a time
        self._task: asyncio.Task[None] | None = None
        self._control_lock = asyncio.Lock()  # one control at a time (binds to a loop on first wait)
        self._wake: asyncio.Event | None = None
        self._listeners: list[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = []
        self._snapshots = SnapshotJobs()
        self._snapshot_jobs: set[asyncio.Future[float | None]] = set()
        # Done once the last final snapshot begun (pause, step, stop) has read the run.
        self._final_read: asyncio.Future[None] | None = None
        self._periodic_failure: BaseException | None = None  # a periodic save that failed
        # Set once the run may step: at once, or when a restored one is rebuilt and saved.
        self._rebuilt = threading.Event()
        self._restored_from = restored.state if restored is not None else None
        # Shown in ``error`` until the user carries on: restored, or paused as nobody watched.
        self._restore_note: str | None = None
        self._disk_full = False  # paused on a full disk: room first before stepping again
        self._reopen_log = False  # ... and the run rebuilt from its log (a log write failed)
        # Auto-resume: the loop the session ran on, and whether it runs on when the robot's
        # link is back (it was running when the link dropped, and ``config.auto_resume``).
        self._loop: asyncio.AbstractEventLoop | None = None
        self._resume_when_linked = False
        # Asked before the session runs on by itself: ServiceError if it may not (the
        # manager's running limit); None: it may.
        self.may_start: Callable[[], None] | None = None
        self._brake_lock = threading.Lock()  # teleop stops: one at a time, and one more at most
        self._braking = self._brake_again = False
        if restored is None:
            self._run = self._open_run(None)
            self._rebuilt.set()
        else:
            self.state = SessionState.PAUSED
            self.error = self._restore_note = rebuilding_note(restored.state)
            self.snapshot_at = restored.snapshot_at
            self._run = self._open_resumed(None)

    def _open_run(self, view: LiveView | None) -> SessionRun | RemoteRun:
        """A fresh source, engine and log (at creation and on reset)."""
        log_path = self._storage.session_log_path(self.id)
        if self.in_worker_process:
            return RemoteRun(self.id, self.config, self._open_source(), log_path, view)
        return SessionRun(self.id, self.config, self._open_source(), log_path, view)

    def _open_resumed(self, view: LiveView | None) -> SessionRun | RemoteRun:
        """A run that carries on from the session's log (``session_restore``), not yet rebuilt."""
        log_path = self._storage.session_log_path(self.id)
        source = self._open_source()
        if self.in_worker_process:
            return RemoteRun(self.id, self.config, source, log_path, view, resumed=True)
        return ResumedRun(self.id, self.config, source, log_path, view)

    # ------------------------------------------------------------- the current run

    @property
    def source(self) -> Source:
        return self._run.source

    @property
    def engine(self) -> SlamEngine:
        """The run's engine; not here when the run is in a worker process."""
        run = self._run
        if isinstance(run, RemoteRun):
            raise AttributeError("this session's engine runs in a worker process")
        return run.engine

    @property
    def view(self) -> LiveView:
        """What viewers see; the same object across resets."""
        return self._run.view

    @property
    def steps(self) -> int:
        return self._run.steps

    @property
    def last_t(self) -> float:
        """The robot time of the last scan (s); NaN before the first."""
        return self._run.last_t

    def stats(self) -> dict[str, Any]:
        """Figures for the API and the frames; NaN where not known (yet)."""
        return self._run.stats()

    # ------------------------------------------------------------ synchronous core

    def step_blocking(self, budget_s: float = 0.0) -> float:
        """One step (see :meth:`SessionRun.step`); returns the robot time it took (s).
        ``budget_s``: a run in a worker process steps on for up to that long (the round
        trip to the worker is paid once for all of them).

        A step that ends the run saves the final snapshot, then sets the state
        (finished / disconnected / failed). An ended run lets its robot go; one that lost
        its robot's link while running runs on by itself when the link is back
        (``config.auto_resume``).
        """
        self._rebuilt.wait()
        with self._lock:
            if not self.state.active:
                return 0.0
            run = self._run
            if isinstance(run, RemoteRun):
                outcome = run.step_batch(self.state, budget_s)
            else:
                outcome = run.step(self.state)
            if outcome.disk_full:
                # Give the reserve back so that the final snapshot, and deletes, find room;
                # the run carries on from its log once there is room again.
                self._storage.reserve.release()
                self._disk_full = self._reopen_log = True
            if outcome.ended is None:
                return outcome.robot_dt_s
            self._halt_teleop()
            if outcome.ended is SessionState.DISCONNECTED and not self.state.active:
                return outcome.robot_dt_s  # stopped meanwhile: the robot was let go under it
            was_running = self.state is SessionState.RUNNING
            self._finish(outcome.ended, outcome.error)
            if not self.state.active:
                self._run.release_robot()
            elif self.state is SessionState.DISCONNECTED:
                self._resume_when_linked = (
                    was_running and outcome.link_lost and self.config.auto_resume
                )
                self._resume_if_linked()  # the link may be back already
            return outcome.robot_dt_s

    async def _reopen_after_disk_full(self) -> None:
        """Before a run that paused on a full disk steps again: room first, then the run
        rebuilt from its log (which ends with the last step taken: a write the disk cut short
        is cut off, or completed, and then replayed like any other)."""
        if not self._disk_full:
            return
        if not self._storage.reserve.restore():
            raise DiskFullError("the session cannot carry on yet")
        self._disk_full = False
        if self._reopen_log:
            self._reopen_log = False
            await self._in_worker(self._reopen_from_log)

    def _reopen_from_log(self) -> None:
        with self._lock:
            with contextlib.suppress(OSError, LinkError):  # the log's last flush may fail
                self._run.close()
            self._run = self._open_resumed(self.view)
            self._restored_from = SessionState.PAUSED
            self._rebuilt.clear()
        self.rebuild_blocking()

    def _finish(self, state: SessionState, error: str | None) -> None:
        """End the run, but only after its final snapshot is saved: whoever sees the
        final state can download the final map."""
        try:
            self.write_snapshot(final=(state, error))
        except Exception as snapshot_error:  # the run's end must be recorded all the same
            log.exception("session %s: the final map could not be saved", self.id)
            error = (
                f"{error + '; ' if error else ''}the final map could not be saved: {snapshot_error}"
            )
        self._end(state, error)

    def _end(self, state: SessionState, error: str | None) -> None:
        self.state = state
        self.error = error
        self.updated = time.time()
        self.view.set_status(state, self.stats())
        self._storage.update_session(
            self.id,
            state=state,
            finish_reason=self._run.finish_reason,
            steps=self.steps,
            error=error,
            clear_error=error is None,
        )

    def rebuild_blocking(self) -> None:
        """Rebuild a restored session from its log (``session_restore``), then save the rebuilt
        map as a pause does: it is what a replay of the log gives. Steps wait for this; closing
        the session stops it. A log or source that cannot carry on fails the session, saying
        why; a run that had reached its step limit (the server stopped as it ended) finishes."""
        run = self._run
        try:
            with self._lock:
                rebuilt: ResumedRun | RemoteRun | None = (
                    run if isinstance(run, ResumedRun) else None
                )
                if isinstance(run, RemoteRun) and run.resumed:
                    rebuilt = run
                if self._rebuilt.is_set() or rebuilt is None:
                    return
                was = self._restored_from or SessionState.PAUSED
                try:
                    if self.closed or not rebuilt.rebuild(lambda: self.closed):
                        return
                except Exception as error:
                    log.exception("session %s could not be rebuilt from its log", self.id)
                    why = f"it could not be rebuilt from its log ({error})"
                    self._end(SessionState.FAILED, ended_note(was, why, self.snapshot_at))
                    return
                if self._restore_note is not None and self.error == self._restore_note:
                    self.error = self._restore_note = rebuilt_note(was, self.steps)
                    self._storage.update_session(self.id, error=self.error)
            if self.steps >= self.config.max_steps:
                run.finish(FinishReason.STEP_LIMIT)
                self._finish(SessionState.FINISHED, None)
            else:
                self.write_snapshot()
        except Exception:  # a worker's error would go unseen: say it in the server's log
            log.exception("session %s: its rebuilt map could not be saved", self.id)
        finally:
            self._rebuilt.set()
            self.view.set_status(self.state, self.stats())
            self._notify()

    def wait_rebuilt(self, timeout_s: float | None = None) -> bool:
        """Wait until the run may step (a restored one: rebuilt from its log and saved)."""
        return self._rebuilt.wait(timeout_s)

    def _clear_stale_error(self) -> None:
        """The state changes (a start, a step, a pause, a stop): what ``error`` said (the note
        that the session was restored or paused by itself, a lost link, a full disk) is done."""
        self._restore_note = None
        self._resume_when_linked = False  # the user has taken over
        if self.error is not None:
            self.error = None
            self._storage.update_session(self.id, clear_error=True)

    def reset_blocking(self) -> None:
        """Start over with the same settings: new engine, robot back at the start, new log."""
        self._rebuilt.wait()
        with self._lock:
            self.state = SessionState.CREATED
            self.error = self._restore_note = None
            view = self.view
            try:  # an EV3 agent takes one controller at a time: let go first
                self._run.close()
            except (LinkError, OSError):
                log.warning(
                    "session %s: the old link did not close cleanly", self.id, exc_info=True
                )
            self._run = self._open_run(view)
            view.reset(self.state)
            self.updated = time.time()
            view.set_status(self.state, self.stats())

    def write_snapshot(self, final: tuple[SessionState, str | None] | None = None) -> float:
        """Save the map files and the stats (see :func:`snapshots.write_snapshot`) and record
        them in storage, here and now; returns the time. ``final`` is the (state, error) the
        run ends with. The controls do the same in the background (:meth:`_snapshot_later`).

        ``snapshot_at`` in storage is set only after every file is in place, so a
        crash mid-snapshot leaves the previous, complete one described correctly.

        While running, the snapshot is the live map (its cost is bounded by the
        map's size); otherwise the map rebuilt along the best trajectory, exactly
        what the offline runner exports (settling the free space redraws only what
        changed since the last time, see ``settled_free_space``).
        """
        state, error = final if final is not None else (self.state, self.error)
        rebuild = final is not None or self.state is not SessionState.RUNNING
        saved_at = self._snapshots.run(
            lambda: self._read_snapshot(state, error, rebuild), self._save_snapshot
        )
        return saved_at if saved_at is not None else time.time()

    def _read_snapshot(self, state: SessionState, error: str | None, rebuild: bool) -> Capture:
        """What a snapshot saves, read between two steps. ``rebuild``: settle the free space
        first, so that the live map (viewers are sent its changed tiles) is what the files hold."""
        with self._lock:
            stats = nan_to_none(self.stats())
            reason = self._run.finish_reason
            if self.steps == 0:
                return Capture(state, error, reason, 0, stats, None, final=False)
            grid = self._run.capture_map(rebuild)
            stats = nan_to_none(self.stats())  # again: with the coverage measured on ``grid``
            return Capture(state, error, reason, self.steps, stats, grid, final=rebuild)

    def _save_snapshot(self, capture: Capture) -> float:
        """Write the files of ``capture`` and record them. The state and error are recorded
        only if they are still the session's: otherwise what changed them (a resume, a stop,
        the end of the run) has recorded its own."""
        described: dict[str, Any] = {}
        if self.state is capture.state and self.error == capture.error:
            described = {"state": capture.state, "finish_reason": capture.finish_reason}
        if capture.grid is None:
            self._storage.update_session(self.id, steps=0, stats=capture.stats, **described)
            return time.time()
        if described:
            described.update(error=capture.error, clear_error=capture.error is None)
        saved_at = snapshots.write_snapshot(
            self._storage.session_map_dir(self.id),
            capture.grid,
            capture.stats,
            with_quadtree=capture.final,
            history=self.view.history,
        )
        self.snapshot_at = saved_at
        self._storage.update_session(
            self.id, steps=capture.steps, stats=capture.stats, snapshot_at=saved_at, **described
        )
        return saved_at

    def _snapshot_later(self, *, final: bool) -> asyncio.Future[None]:
        """Start a snapshot in a worker; returns a future done once it has read the run (the
        engine may step again then), while its files are still being written.

        ``final`` (pause, step, stop): the rebuilt map, waiting for a save still under way;
        otherwise (periodic, while running) the live map, skipped if a save is under way."""
        loop = asyncio.get_running_loop()
        read: asyncio.Future[None] = loop.create_future()

        def taken() -> None:
            with contextlib.suppress(RuntimeError):  # the loop has closed
                loop.call_soon_threadsafe(_resolve, read)

        state, error = self.state, self.error
        # The job's count ends exactly once: by the job, or, when it was cancelled before a
        # worker began it (a server shutting down), by that cancellation. Else close() would
        # wait for a job that never runs.
        claim = threading.Lock()

        def job() -> float | None:
            if not claim.acquire(blocking=False):
                return None
            try:
                return self._snapshots.run(
                    lambda: self._read_snapshot(state, error, final),
                    self._save_snapshot,
                    taken=taken,
                    wait=final,
                )
            finally:
                self._snapshots.end()

        def dropped(done: asyncio.Future[float | None]) -> None:
            if done.cancelled() and claim.acquire(blocking=False):
                self._snapshots.end()

        self._snapshots.begin()
        try:
            saving = asyncio.ensure_future(self._in_worker(job))
        except BaseException:
            self._snapshots.end()
            raise
        saving.add_done_callback(dropped)
        self._snapshot_jobs.add(saving)
        saving.add_done_callback(lambda done: self._snapshot_done(done, final))
        if final:
            self._final_read = read
        return read

    def _snapshot_done(self, saving: asyncio.Future[float | None], final: bool) -> None:
        """A snapshot job ended: a periodic one that failed fails the run (the loop raises
        it); a final one that failed is logged and said, as at the end of a run."""
        self._snapshot_jobs.discard(saving)
        if saving.cancelled() or saving.exception() is None:
            return
        error = saving.exception()
        assert error is not None
        if not final and self._task is not None:
            self._periodic_failure = error
            return
        log.error("session %s: the map could not be saved", self.id, exc_info=error)
        if final:
            said = f"the final map could not be saved: {error}"
            self.error = f"{self.error}; {said}" if self.error else said
            self._storage.update_session(self.id, error=self.error)
            self.view.set_status(self.state, self.stats())
            self._notify()

    async def _after_final_read(self) -> None:
        """Wait until the last final snapshot begun has read the run: what the files hold
        is the run as it was paused or stepped, not a step later."""
        read = self._final_read
        if read is not None:
            await asyncio.shield(read)

    @property
    def saving_map(self) -> bool:
        """Whether a snapshot begun is still writing its files (downloads wait for it)."""
        return bool(self._snapshot_jobs)

    async def map_files_ready(self) -> None:
        """Wait until the snapshots begun so far have their files in place (or have failed):
        a download after a pause or stop gets the map as it was then, not the one before."""
        pending = list(self._snapshot_jobs)
        if pending:
            await asyncio.gather(*pending, return_exceptions=True)

    async def _snapshots_saved(self) -> None:
        """Wait until every snapshot begun has its files in place (or has failed)."""
        while self._snapshot_jobs:
            await asyncio.gather(*list(self._snapshot_jobs), return_exceptions=True)

    def teleop(self, command: str) -> None:
        """Drive by hand: forward/back/left/right (or W/A/S/D) plays next, instead of any
        command waiting (``TeleopPolicy.push``: one waits at most, so a key pressed again or
        held down books no more driving); ``stop`` drops the waiting one and brakes the robot
        at once, cutting a move under way short. Either cancels a goal being driven to: the
        user has taken over. ``stats.teleop`` tells what waits and what plays."""
        policy = self.source.policy
        if not isinstance(policy, TeleopPolicy):
            raise ControlError(
                409, "this session is not driven by teleop; create one with policy 'teleop'"
            )
        stop = command.strip().lower() == "stop"
        if not stop:
            try:
                name = command_for_key(command)
            except ValueError as error:
                raise ControlError(422, str(error)) from None
        self._cancel_goal("cancelled by a teleop command")
        if stop:
            policy.clear()
            self._brake()
        else:
            policy.push(name)
        self.view.set_status(self.state, self.stats())
        self._notify()
        if self._wake is not None:
            self._wake.set()

    def _brake(self) -> None:
        """Stop the wheels now (``SessionRun.brake``); a move under way is cut short with a
        stop to the link, sent in a worker: not on the event loop, and without waiting for
        the step (a link takes a stop while a move runs: the EV3 agent cuts it short; the
        simulator has nothing to stop). One stop is sent at a time, and stops asked for
        meanwhile make one more at most: a flood of stops does not flood the robot."""
        if not self._run.brake():
            return  # nothing turns the wheels; what the step had yet to do is dropped
        with self._brake_lock:
            if self._braking:
                self._brake_again = True
                return
            self._braking = True
        link = self.source.link

        def send_stops() -> None:
            while True:
                with contextlib.suppress(LinkError):  # nothing to stop on a lost robot
                    link.stop()
                with self._brake_lock:
                    if not self._brake_again:
                        self._braking = False
                        return
                    self._brake_again = False

        if self._executor is not None:
            with contextlib.suppress(RuntimeError):  # the workers have shut down: here, then
                self._executor.submit(send_stops)
                return
        send_stops()

    def _halt_teleop(self) -> None:
        """The run no longer steps (paused, stopped, ended, the robot lost): no command is
        being played any more."""
        policy = self.source.policy
        if isinstance(policy, TeleopPolicy):
            policy.halt()

    async def go_to(self, x_m: float, y_m: float) -> None:
        """Drive to a point of the map frame, instead of any goal before it; the session's
        policy goes on once the goal is reached, found unreachable or cancelled.

        A goal that the map shows in a wall, in unseen space or out of reach is refused
        (422) with the reason; before the first scan, the first scan's map decides. A
        created, paused or disconnected session starts: a user who picks a goal wants the
        robot to go there (the manager checks the running limit first).
        """
        async with self._control_lock:
            if self.source.policy is None:
                raise ControlError(
                    409, "a replay plays a recorded log back: there is no robot to drive"
                )
            if not self.state.active:
                raise ControlError(
                    409, f"the session is {self.state}; reset it to drive the robot again"
                )
            radius_m = self.source.link.robot.radius_m
            goal = GoTo((x_m, y_m), GoToSettings(robot_radius_m=radius_m))
            problem = await self._in_worker(lambda: self._goal_problem(goal))
            if problem is not None:
                raise ControlError(422, problem)
            self._run.set_goal(goal)
            self.view.set_status(self.state, self.stats())
            if self.state is SessionState.RUNNING:
                if self._wake is not None:
                    self._wake.set()  # a waiting teleop run scans again
            else:
                await self._start()
            self._notify()

    def _goal_problem(self, goal: GoTo) -> str | None:
        self._rebuilt.wait()  # a restored run's map, once rebuilt
        with self._lock:  # the engine's map, between two steps
            return self._run.goal_problem(goal)

    def cancel_goal(self) -> None:
        """Stop driving to the goal, if one is driven to (a move under way is finished)."""
        self._cancel_goal("cancelled")

    def _cancel_goal(self, detail: str) -> None:
        if self._run.goal_driving:
            self._run.cancel_goal(detail)
            self.view.set_status(self.state, self.stats())
            self._notify()

    def close(self, reason: str = "the session was deleted") -> None:
        """Release the link and the log; viewers are told the session is gone, and why.

        A snapshot being written is finished first; one still waiting for a worker is
        dropped (at shutdown :meth:`wait_stopped` has waited for them all before)."""
        self.closed_reason = reason
        self.closed = True
        self._resume_when_linked = False  # nothing runs on by itself any more
        self._snapshots.closed = True
        self._notify()
        if not self._snapshots.wait_idle(timeout_s=CLOSE_WAIT_S):
            log.error(
                "session %s: a snapshot did not end within %.0f s; closing anyway",
                self.id,
                CLOSE_WAIT_S,
            )
        with self._lock:
            self._run.close()

    def record(self) -> SessionRecord:
        """The session as storage and the API describe it."""
        return SessionRecord(
            id=self.id,
            # a replay of a simulator log reports the world it was recorded in, if known here
            world_id=self.config.world_id or self.source.world_id,
            log_id=self.config.log_id,
            settings={
                **self.config.to_json(),
                "speed": self.speed,
                "rectilinear_walls": self._run.settings.rectilinear_walls,  # in effect
            },
            state=self.state,
            steps=self.steps,
            stats=nan_to_none(self.stats()),
            error=self.error,
            snapshot_at=self.snapshot_at,
            created=self.created,
            updated=self.updated,
            finish_reason=self._run.finish_reason,
        )

    def world_placement(self) -> dict[str, Any] | None:
        """Where the world image lies under the map, for the snapshot frame (simulator and
        replays of simulator logs recorded in a world this server has)."""
        world, world_id = self.source.world, self.source.world_id
        map_to_world = self._run.map_to_world
        if world is None or world_id is None or map_to_world is None:
            return None
        return {
            "id": world_id,
            "image_url": f"/api/worlds/{world_id}/image",
            "resolution_m": world.resolution_m,
            "origin": list(world.origin),
            "width_px": world.cols,
            "height_px": world.rows,
            # The SLAM map frame's pose in the world: world point = map_to_world ⊕ map point;
            # the identity when the map starts at the world's start pose (docs/formats.md).
            "map_to_world": list(map_to_world),
        }

    # ------------------------------------------------------------ listeners

    def link_changed(self, connected: bool, reason: str | None) -> None:
        """Called by a robot link's thread when the robot goes away or comes back; a session
        that lost the link while it ran runs on (``config.auto_resume``)."""
        self.view.set_status(self.state, self.stats())
        self._notify()
        if connected:
            self._resume_if_linked()

    def _resume_if_linked(self) -> None:
        """From any thread: if the session went disconnected while running, may run on by
        itself, and its link is up, start it again on its event loop."""
        loop = self._loop
        if (
            loop is None
            or not self._resume_when_linked
            or self.state is not SessionState.DISCONNECTED
            or not self.source.link.connected
        ):
            return
        with contextlib.suppress(RuntimeError):  # the loop has closed: nothing runs any more
            asyncio.run_coroutine_threadsafe(self._auto_resume(), loop)

    async def _auto_resume(self) -> None:
        """Run on after the link came back, as a start would (within the running limit), unless
        a control came first; the error that said the link was lost goes with the state."""
        try:
            async with self._control_lock:
                if (
                    self.closed
                    or not self._resume_when_linked
                    or self.state is not SessionState.DISCONNECTED
                    or not self.source.link.connected
                ):
                    return
                await self._join()  # the loop that lost the link has ended
                self._resume_when_linked = False
                if self.may_start is not None:
                    try:
                        self.may_start()
                    except ServiceError as refusal:
                        self.error = (
                            f"the link to the EV3 is back, but the session cannot run on by "
                            f"itself: {refusal.detail}, then Start carries on"
                        )
                        self._storage.update_session(self.id, error=self.error)
                        self.view.set_status(self.state, self.stats())
                        self._notify()
                        return
                log.info("session %s runs on: the link to the robot is back", self.id)
                await self._start()
        except Exception:  # a task's error would go unseen: say it in the server's log
            log.exception("session %s could not run on by itself", self.id)

    def subscribe(self) -> asyncio.Event:
        """An event set whenever the session changes (call from the event loop)."""
        event = asyncio.Event()
        self._listeners.append((asyncio.get_running_loop(), event))
        return event

    def unsubscribe(self, event: asyncio.Event) -> None:
        self._listeners = [(loop, e) for loop, e in self._listeners if e is not event]

    def _notify(self) -> None:
        for loop, event in list(self._listeners):
            with contextlib.suppress(RuntimeError):  # loop closed
                loop.call_soon_threadsafe(event.set)

    # ------------------------------------------------------- asynchronous controls

    @property
    def running(self) -> bool:
        return self.state is SessionState.RUNNING

    async def start(self) -> None:
        async with self._control_lock:
            await self._start()

    async def _start(self) -> None:
        if self.state is SessionState.RUNNING:
            return
        if not self.state.can_start:
            raise ControlError(
                409, f"the session is {self.state}; reset it to run again, or create a new one"
            )
        await self._reopen_after_disk_full()
        self.state = SessionState.RUNNING
        self.updated = time.time()
        self._clear_stale_error()
        self._loop = asyncio.get_running_loop()  # where the run goes on after a lost link
        self.view.set_status(self.state, self.stats())
        self._storage.update_session(self.id, state=SessionState.RUNNING)
        self._wake = asyncio.Event()
        self._task = asyncio.create_task(self._run_loop(), name=f"session {self.id}")
        self._arm_idle_pause()
        self._notify()

    async def pause(self) -> None:
        async with self._control_lock:
            await self._pause()

    async def _pause(self, note: str | None = None) -> None:
        """Pause after the step under way, the robot's motors stopped; ``note`` says why it
        paused (in ``error`` until the user carries on), when it paused by itself."""
        if self.state is not SessionState.RUNNING:
            raise ControlError(409, f"the session is {self.state}, not running")
        self.state = SessionState.PAUSED
        self.updated = time.time()
        self._clear_stale_error()
        if note is not None:  # with the state: a session read as paused says why at once
            self.error = self._restore_note = note
        await self._join()
        await self._in_worker(self._halt_robot)
        if note is not None and self.state is SessionState.PAUSED:  # not ended meanwhile
            self._storage.update_session(self.id, error=note)
        self._record_state()
        self._snapshot_later(final=True)  # the answer does not wait for the map files
        self._notify()

    def _record_state(self) -> None:
        """Show and store the state a control has put the session in; the snapshot that
        follows records its files, steps and stats when they are in place."""
        self.view.set_status(self.state, self.stats())
        self._storage.update_session(
            self.id,
            state=self.state,
            finish_reason=self._run.finish_reason,
            steps=self.steps,
            error=self.error,
            clear_error=self.error is None,
        )

    async def step(self) -> None:
        async with self._control_lock:
            await self._step()

    async def _step(self) -> None:
        if self.state is SessionState.RUNNING:
            raise ControlError(409, "the session is running; pause it before stepping")
        if not self.state.can_start:
            raise ControlError(409, f"the session is {self.state}; reset it to step again")
        await self._reopen_after_disk_full()
        self.state = SessionState.PAUSED
        self._clear_stale_error()
        await self._after_final_read()
        await self._in_worker(self.step_blocking)
        self._halt_teleop()  # paused: the scan after the command waits for the next step
        self._record_state()
        self._snapshot_later(final=True)
        self._notify()

    async def stop(self) -> None:
        async with self._control_lock:
            await self._stop()

    async def _stop(self) -> None:
        """End the run and keep its results (state finished, reason stopped). A real robot
        is let go at once, before the step under way ends (which that step does not
        survive): its motors stop, its link closes for good, its agent is free."""
        if not self.state.active:
            return
        self.state = SessionState.FINISHED
        self._clear_stale_error()
        self._run.finish(FinishReason.STOPPED)
        policy = self.source.policy
        if isinstance(policy, TeleopPolicy):
            policy.clear()  # nothing waiting plays after the stop
        self.updated = time.time()
        await self._in_worker(self._run.release_robot)
        await self._join()
        self._halt_teleop()
        self._record_state()
        self._snapshot_later(final=True)  # the answer does not wait for the map files
        self._notify()

    async def reset(self) -> None:
        async with self._control_lock:
            await self._reset()

    async def _reset(self) -> None:
        if self.state is SessionState.RUNNING:
            self.state = SessionState.PAUSED
            await self._join()
        await self._snapshots_saved()  # the old run's files land before the new run begins
        await self._in_worker(self.reset_blocking)
        self._storage.update_session(self.id, state=SessionState.CREATED, steps=0, clear_error=True)
        self._notify()

    def set_speed(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed >= 0):
            raise ControlError(422, "speed is a real-time factor >= 0 (0: as fast as possible)")
        self.speed = speed
        if self._wake is not None:
            self._wake.set()

    async def _in_worker(self, function: Callable[[], _T]) -> _T:
        """Run engine and robot work off the event loop, so the server keeps answering."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, function)

    async def wait_stopped(self) -> None:
        """Wait until the run loop has ended and every snapshot begun (the final one of a
        pause or stop among them) has its files in place."""
        task = self._task
        if task is not None:
            await asyncio.shield(task)
        await self._snapshots_saved()

    async def _join(self) -> None:
        task, self._task = self._task, None
        if self._wake is not None:
            self._wake.set()
        if task is not None and task is not asyncio.current_task():
            await task

    def _halt_robot(self) -> None:
        """Stop the robot's motors: a paused robot stands still, whatever a command cut
        short would do (nothing to stop in the simulator, a replay, or on a lost robot)."""
        with self._lock, contextlib.suppress(LinkError):
            self.source.link.stop()

    # ----------------------------------------------------- viewers and the idle pause

    @property
    def viewers(self) -> int:
        """The WebSocket viewers attached now."""
        return self._viewers

    def viewer_joined(self) -> None:
        """A viewer attached (call from the event loop): the countdown to the idle pause stops."""
        self._viewers += 1
        self._disarm_idle_pause()

    def viewer_left(self) -> None:
        """A viewer went away; when it was the last, the countdown to the idle pause begins."""
        self._viewers = max(0, self._viewers - 1)
        self._arm_idle_pause()

    def _arm_idle_pause(self) -> None:
        """A running session that nobody watches pauses in ``idle_pause_s``, counted from its
        start or from when its last viewer left, unless a viewer attaches first."""
        self._disarm_idle_pause()
        if self.idle_pause_s > 0 and self._unwatched():
            self._idle_timer = asyncio.get_running_loop().call_later(
                self.idle_pause_s, self._idle_pause_due, self._idle_generation
            )

    def _disarm_idle_pause(self) -> None:
        self._idle_generation += 1  # a pause already due but not yet begun is called off too
        timer, self._idle_timer = self._idle_timer, None
        if timer is not None:
            timer.cancel()

    def _unwatched(self) -> bool:
        return self.running and self._viewers == 0 and not self.closed

    def _idle_pause_due(self, generation: int) -> None:
        if generation == self._idle_generation and self._unwatched():
            task = asyncio.ensure_future(self._pause_unwatched(generation))
            self._idle_pausing.add(task)
            task.add_done_callback(self._idle_pausing.discard)

    async def _pause_unwatched(self, generation: int) -> None:
        async with self._control_lock:
            if generation != self._idle_generation or not self._unwatched():
                return  # a viewer came, or a control came first (a pause, a new start)
            log.info("session %s pauses: nobody watched it for %g s", self.id, self.idle_pause_s)
            try:
                await self._pause(idle_pause_note(self.idle_pause_s))
            except Exception:  # a task's error would go unseen: say it in the server's log
                log.exception("session %s could not pause by itself", self.id)

    # ------------------------------------------------------------- the run loop

    async def _run_loop(self) -> None:
        """Step while running, pacing by robot time / speed, snapshotting on schedule.

        A periodic snapshot is read between two steps and saved while the run goes on; it
        is due every ``snapshot_interval_s``, or less often when reading it takes more than
        SNAPSHOT_TIME_SHARE of the time, and waits while the one before is still saved."""
        try:
            await self._after_final_read()  # the snapshot of the pause before reads first
            snapshot_due = time.monotonic() + self.snapshot_interval_s
            while self.state is SessionState.RUNNING:
                assert self._wake is not None
                self._wake.clear()  # set again by pause/stop/reset, teleop and speed changes
                if self._teleop_idle():
                    await self._wait_for_wake()
                    continue
                started = time.monotonic()
                batch = functools.partial(
                    self.step_blocking, STEP_BATCH_S if self.speed == 0 else 0
                )
                robot_dt = await self._in_worker(batch)
                self._notify()
                if await self._paused_by_a_full_disk():
                    continue  # the loop ends: the session is paused
                now = time.monotonic()
                if (
                    self.state is SessionState.RUNNING
                    and now >= snapshot_due
                    and not self._snapshots.saving
                ):
                    await self._snapshot_later(final=False)
                    read_s = time.monotonic() - now
                    snapshot_due = now + max(self.snapshot_interval_s, read_s / SNAPSHOT_TIME_SHARE)
                if self.speed > 0 and robot_dt > 0:
                    await self._sleep(robot_dt / self.speed - (time.monotonic() - started))
                else:
                    await asyncio.sleep(0)  # let requests and viewers in between steps
            if self._task is asyncio.current_task():
                # Ended by itself (step limit, policy done, replay exhausted, error), after
                # its final snapshot; pause, stop and reset write theirs after joining.
                self._task = None
        except Exception as error:  # keep the server alive and say what happened
            log.exception("session %s failed in its run loop", self.id)
            self._end(SessionState.FAILED, f"{type(error).__name__}: {error}")
            try:
                await self._in_worker(self._run.release_robot)
                await self._in_worker(self.write_snapshot)
            except Exception:
                log.exception("session %s: the map could not be saved after the failure", self.id)
        finally:
            self._halt_teleop()  # whatever ended the loop, no command is being played now
            self._notify()

    async def _paused_by_a_full_disk(self) -> bool:
        """A periodic snapshot saved in the background failed: on a full disk the run pauses
        (the reserve given back for its final snapshot; its log is whole), else it fails."""
        failure, self._periodic_failure = self._periodic_failure, None
        if failure is None:
            return False
        if not is_disk_full(failure):
            raise failure
        log.warning("session %s paused: the disk is full", self.id)
        self._storage.reserve.release()
        self._disk_full = True
        await self._in_worker(lambda: self._finish(SessionState.PAUSED, DISK_FULL_PAUSE))
        return True

    async def _sleep(self, delay_s: float) -> None:
        """Wait for the pace, but wake at once on pause, stop or a speed change."""
        if delay_s <= 0 or self._wake is None or self.state is not SessionState.RUNNING:
            await asyncio.sleep(0)
            return
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._wake.wait(), timeout=delay_s)

    def _teleop_idle(self) -> bool:
        """A teleop session scans only when a command waits, one has just been played, or a
        goal is being driven to."""
        policy = self.source.policy
        return (
            isinstance(policy, TeleopPolicy)
            and self.steps > 0
            and not self._run.last_actions
            and not policy.pending
            and not self._run.goal_driving
        )

    async def _wait_for_wake(self) -> None:
        assert self._wake is not None
        await self._wake.wait()


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)
