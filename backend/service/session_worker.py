"""A session's run in a worker process of its own, so that sessions use every core.

Most of a step (the simulator, the policy, the live map's hygiene, numpy on small
arrays) holds the interpreter lock; only the numba kernels release it (about a sixth of
a step: ``python -m backend.bench.step_gil``). Threads in one process therefore share
one core. So a simulated or replayed session runs its :class:`SessionRun` (source,
engine, policy, its ``log.jsonl``) in a worker process, and the server keeps the
:class:`~backend.service.session.Session` (state, controls, storage, snapshots' files)
with a :class:`RemoteRun` in the run's place: the same methods, each a request over a
pipe with a reply. Every reply carries what changed in the worker's live view since the
reply before (``LiveView.changes_since``) and its history's new rows, which the server's
mirror view takes (``LiveView.apply_changes``), so viewers are served from the server as
before, and each change crosses the pipe once whatever the number of viewers.

The worker reads requests on its main thread. Steps, snapshot reads, goal checks and the
rebuild after a restart run one at a time on a second thread; what may overtake a step
(finish, a goal set or cancelled, cancelling a rebuild) is answered at once, as the
event loop does in a session that runs in the server. While running as fast as possible,
one request runs steps for up to ``budget_s`` (:meth:`RemoteRun.step_batch`), so the
round trip is paid per batch, not per step.

A worker ends when its session closes it, and by itself when the server goes away (the
pipe's end of file; a step under way is the last line of its log, which a restart
replays). Workers are forked from a process that has imported the engine and loaded its
compiled kernels already (``forkserver``, ``worker_preload``), so that one starts in well
under a second.

EV3 sessions and teleop sessions stay in the server process: an EV3 waits on its robot
(seconds a scan), a teleop session on its driver, and both need a stop to overtake a
move under way (``SessionRun.brake``), which stays simple with the link in the server.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import multiprocessing
import multiprocessing.forkserver
import os
import pickle
import queue
import threading
import time
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from backend.explore.actions import Action
from backend.explore.go_to import GoTo, GoToSettings
from backend.explore.registry import make_policy
from backend.links.replay_link import ReplayLink
from backend.links.sim_link import open_sim_link
from backend.logs.open_log import open_log
from backend.service.live_view import Cursor, LiveView
from backend.service.session_restore import ResumedRun
from backend.service.session_run import SessionConfig, SessionRun, Source, StepOutcome
from backend.service.session_state import FinishReason, SessionState
from backend.service.stats_history import Row
from backend.sim.world import World
from backend.slam.grid_map import OccupancyGrid
from backend.slam.pose import Pose
from backend.slam.settings import SlamSettings

log = logging.getLogger(__name__)

START_LIMIT_S = 120.0  # a worker that has not said it is ready by then has failed
CLOSE_LIMIT_S = 30.0  # closing waits this long for the step under way and the log's close
READY = 0  # the request id of the worker's first message (its run is open)
# Workers run at a lower priority than the server, which then gets a core at once for what
# must not wait (the health check, controls, frames); the workers take every cycle left.
WORKER_NICENESS = 10
# Answered by the worker's reader thread at once, even while a step runs.
_AT_ONCE = frozenset({"finish", "set_goal", "cancel_goal", "cancel_rebuild", "stats"})


def runs_in_worker(config: SessionConfig) -> bool:
    """Whether a session with ``config`` runs in a worker process (when the service uses
    them): simulated and replayed sessions, not EV3 or teleop ones (module docstring)."""
    return config.source in ("sim", "log") and config.policy != "teleop"


class WorkerGoneError(RuntimeError):
    """The worker process ended (killed, out of memory) while the session still needed it."""


@dataclass(frozen=True)
class WorkerSpec:
    """What a worker needs to open the session's run itself (everything picklable)."""

    session_id: str
    config: SessionConfig
    kind: str  # "sim" | "replay"
    world: World | None
    world_id: str | None
    meta: dict[str, Any]
    recorded_start: Pose | None
    replay_path: Path | None
    log_path: Path
    resumed: bool  # a ResumedRun: appends to its log, rebuilt from it on request

    @classmethod
    def of(
        cls, session_id: str, config: SessionConfig, source: Source, log_path: Path, resumed: bool
    ) -> WorkerSpec:
        if source.kind not in ("sim", "replay"):
            raise ValueError(f"a {source.kind} session does not run in a worker process")
        if source.kind == "replay" and source.replay_path is None:
            raise ValueError("a replay that runs in a worker needs its log's path")
        return cls(
            session_id,
            config,
            source.kind,
            source.world,
            source.world_id,
            dict(source.meta),
            source.recorded_start,
            source.replay_path,
            log_path,
            resumed,
        )

    def open_source(self) -> Source:
        """The source as the manager opens it, opened again in the worker."""
        if self.kind == "sim":
            assert self.world is not None and self.config.policy is not None
            link = open_sim_link(self.world, sensor_kind=self.config.sensor, seed=self.config.seed)
            policy = make_policy(self.config.policy, link.sensor, link.robot)
            return Source(link, policy, self.world, self.world_id, dict(self.meta), "sim")
        assert self.replay_path is not None
        return Source(
            ReplayLink(open_log(self.replay_path)),
            None,
            self.world,
            self.world_id,
            dict(self.meta),
            "replay",
            self.recorded_start,
            self.replay_path,
        )

    def open_run(self) -> SessionRun:
        kind = ResumedRun if self.resumed else SessionRun
        return kind(self.session_id, self.config, self.open_source(), self.log_path)


# ------------------------------------------------------------------ the worker's side


def _portable(error: BaseException) -> BaseException:
    """``error`` if it survives pickling, else a RuntimeError that says the same."""
    try:
        copy = pickle.loads(pickle.dumps(error))
        if isinstance(copy, BaseException) and str(copy) == str(error):
            return error
    except Exception:  # any failure to round-trip: fall back to the text
        pass
    return RuntimeError(str(error) or type(error).__name__)


def serve(conn: Connection, spec: WorkerSpec) -> None:
    """The worker process's entry point: open the run, say so, then answer requests."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICENESS)
    try:
        run = spec.open_run()
    except BaseException as error:  # the server raises it where the session is created
        conn.send((READY, False, _portable(error), None, [], {}))
        return
    _Worker(conn, run).serve()


def _same_row(a: Row, b: Row) -> bool:
    """Equal rows, NaN (a figure not known) equal to NaN."""
    return len(a) == len(b) and all(
        x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True)
    )


class _Worker:
    def __init__(self, conn: Connection, run: SessionRun) -> None:
        self._conn = conn
        self._run = run
        self._send_lock = threading.Lock()  # one reply at a time, each with the changes since
        self._cursor = Cursor()
        self._last_row: Row | None = None  # the history's newest row sent
        self._jobs: queue.Queue[tuple[int, str, tuple[Any, ...]] | None] = queue.Queue()
        self._cancel_rebuild = threading.Event()

    def serve(self) -> None:
        self._reply(READY, True, None)
        stepper = threading.Thread(target=self._work, name="session steps", daemon=True)
        stepper.start()
        while True:
            try:
                request_id, name, args = self._conn.recv()
            except (EOFError, OSError):
                os._exit(0)  # the server has gone: every step taken is in the log already
            if name == "close":
                self._jobs.put(None)
                stepper.join()
                try:
                    self._run.close()
                    self._reply(request_id, True, None)
                except Exception as error:
                    self._reply(request_id, False, _portable(error))
                return
            if name in _AT_ONCE:
                self._answer(request_id, name, args)
            else:
                self._jobs.put((request_id, name, args))

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            self._answer(*job)

    def _answer(self, request_id: int, name: str, args: tuple[Any, ...]) -> None:
        try:
            value = getattr(self, f"_do_{name}")(*args)
        except Exception as error:
            self._reply(request_id, False, _portable(error))
            return
        self._reply(request_id, True, value)

    def _reply(self, request_id: int, ok: bool, value: Any) -> None:
        run = self._run
        with self._send_lock:
            stats = run.stats()
            changes = run.view.changes_since(self._cursor)
            if changes is not None:
                self._cursor = changes.cursor
            rows = self._new_rows()
            fields = {
                "steps": run.steps,
                "last_t": run.last_t,
                "finish_reason": run.finish_reason,
                "last_actions": run.last_actions,
                "goal_driving": run.goal_driving,
                "map_to_world": run.map_to_world,
                "stats": stats,
            }
            try:
                self._conn.send((request_id, ok, value, changes, rows, fields))
            except (BrokenPipeError, EOFError, OSError):
                os._exit(0)

    def _new_rows(self) -> list[Row]:
        """The history's rows since the last reply: of newer steps, and the newest one sent
        before if it was recorded again since (the server's mirror keeps its own word on a
        row otherwise: the session records the figures of each control there)."""
        history = self._run.view.history
        last = self._last_row
        rows = history.rows(since=None if last is None else int(last[0]) - 1)
        if rows and last is not None and _same_row(rows[0], last):
            rows = rows[1:]
        if rows:
            self._last_row = rows[-1]
        return rows

    # ------------------------------------------------------------ requests

    def _do_step(self, state: SessionState, budget_s: float) -> StepOutcome:
        """Steps for up to ``budget_s`` (one at least), until one ends the run or does not
        go on as usual; their robot time summed."""
        run = self._run
        end = time.monotonic() + budget_s
        robot_dt_s = 0.0
        while True:
            outcome = run.step(state)
            robot_dt_s += outcome.robot_dt_s
            if (
                outcome.ended is not None
                or outcome.disk_full
                or run.finish_reason is not None  # stopped meanwhile
                or time.monotonic() >= end
            ):
                break
        run.publish_tiles()  # the viewers see the map as the batch left it
        return replace(outcome, robot_dt_s=robot_dt_s)

    def _do_rebuild(self) -> bool:
        run = self._run
        assert isinstance(run, ResumedRun)
        return run.rebuild(self._cancel_rebuild.is_set)

    def _do_cancel_rebuild(self) -> None:
        self._cancel_rebuild.set()

    def _do_capture(self, rebuild: bool) -> OccupancyGrid:
        return self._run.capture_map(rebuild)

    def _do_goal_problem(self, goal_m: tuple[float, float], settings: GoToSettings) -> str | None:
        return self._run.goal_problem(GoTo(goal_m, settings))

    def _do_set_goal(self, goal_m: tuple[float, float], settings: GoToSettings) -> None:
        self._run.set_goal(GoTo(goal_m, settings))

    def _do_cancel_goal(self, detail: str) -> None:
        self._run.cancel_goal(detail)

    def _do_finish(self, reason: FinishReason) -> None:
        self._run.finish(reason)

    def _do_stats(self) -> None:
        return None  # the reply carries them


# ------------------------------------------------------------------ the server's side

_context_lock = threading.Lock()
_context: multiprocessing.context.BaseContext | None = None


def _worker_context() -> multiprocessing.context.BaseContext:
    """Forked from a process that has imported the engine already (no inherited threads,
    unlike a fork of the server itself); 'spawn' where there is no forkserver."""
    global _context
    with _context_lock:
        if _context is None:
            if "forkserver" in multiprocessing.get_all_start_methods():
                forkserver = multiprocessing.get_context("forkserver")
                forkserver.set_forkserver_preload(["backend.service.worker_preload"])
                _context = forkserver
            else:
                _context = multiprocessing.get_context("spawn")
        return _context


def prestart() -> None:
    """Start the process that workers are forked from now, in the background, so that the
    first session does not wait for it to load the engine (a few seconds)."""

    def start() -> None:
        context = _worker_context()
        if context.get_start_method() == "forkserver":
            try:
                multiprocessing.forkserver.ensure_running()
            except Exception:  # the first worker tries again, and says why if it fails
                log.warning("the session workers' forkserver did not start", exc_info=True)

    threading.Thread(target=start, name="session workers' forkserver", daemon=True).start()


class RemoteRun:
    """A :class:`SessionRun` in a worker process, as the session sees it (module docstring).

    ``source`` is the source as the manager opened it in the server, for what the session
    asks of it (the world, the robot's size, the policy's kind); it never scans. The
    figures (``steps``, ``stats()``…) are the worker's as of its last reply."""

    def __init__(
        self,
        session_id: str,
        config: SessionConfig,
        source: Source,
        log_path: Path,
        view: LiveView | None = None,
        *,
        resumed: bool = False,
    ) -> None:
        self.session_id = session_id
        self.config = config
        self.source = source
        self.resumed = resumed
        walls = config.rectilinear_walls
        self.settings = SlamSettings.for_sensor(
            source.link.sensor,
            particles=config.particles,
            mode=config.mode,
            seed=config.seed,
            **({} if walls is None else {"rectilinear_walls": walls}),
        )
        self.view = (
            view
            if view is not None
            else LiveView(self.settings.tile_size_cells, self.settings.resolution_m)
        )
        self.steps = 0
        self.last_t = math.nan
        self.finish_reason: FinishReason | None = None
        self.last_actions: list[Action] | None = None
        self.goal_driving = False
        self.map_to_world: Pose | None = None
        self._stats: dict[str, Any] = {  # as a run's stats() begin, until the worker's
            "steps": 0,
            "scans_per_s": math.nan,
            "effective_sample_size": math.nan,
            "particles": config.particles,
            "robot_time_s": math.nan,
            "known_area_m2": 0.0,
            "right_angle_confidence": None,
            "finish_reason": None,
            "goal": None,
            **(
                {"position_error_m": math.nan, "coverage": 0.0, "bumps": 0}
                if source.world is not None
                else {}
            ),
        }
        self._ids = itertools.count(READY + 1)
        self._pending: dict[int, Future[Any]] = {}
        self._pending_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._gone: str | None = None  # why the worker cannot answer any more
        self._spec = WorkerSpec.of(session_id, config, source, log_path, resumed)
        self._process: multiprocessing.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._start_lock = threading.Lock()
        if not resumed:  # at once: a source that cannot open refuses the session
            self._start()
        # A run carried on after a restart starts its worker with its rebuild, off the
        # thread that restores sessions: the server answers before any worker is up.

    def _start(self) -> None:
        """Start the worker and wait until its run is open (its error if it cannot)."""
        with self._start_lock:
            if self._process is not None:
                return
            context = _worker_context()
            mine, theirs = context.Pipe()
            self._conn = mine
            process = context.Process(  # type: ignore[attr-defined]
                target=serve,
                args=(theirs, self._spec),
                name=f"session-{self.session_id}",
                daemon=True,
            )
            self._process = process
            process.start()
            theirs.close()
            try:
                if not mine.poll(START_LIMIT_S):
                    raise WorkerGoneError("the session's worker process did not start")
                _, ok, value, changes, rows, fields = mine.recv()
            except (EOFError, OSError, WorkerGoneError):
                self._gone = "the session's worker process did not start"
                self._end_process()
                raise WorkerGoneError(self._gone) from None
            if not ok:
                self._gone = f"the session's worker process could not open its run: {value}"
                self._end_process()
                raise value
            self._take(changes, rows, fields)
            threading.Thread(
                target=self._read, args=(mine,), name=f"session {self.session_id}", daemon=True
            ).start()

    # ------------------------------------------------------------ the pipe

    def _take(self, changes: Any, rows: list[Any], fields: dict[str, Any]) -> None:
        if changes is not None or rows:
            if changes is None:
                self.view.history.merge_rows(rows)
            else:
                self.view.apply_changes(changes, rows)
        self.steps = fields["steps"]
        self.last_t = fields["last_t"]
        self.finish_reason = fields["finish_reason"]
        self.last_actions = fields["last_actions"]
        self.goal_driving = fields["goal_driving"]
        self.map_to_world = fields["map_to_world"]
        self._stats = fields["stats"]

    def _read(self, conn: Connection) -> None:
        """The replies, in the order the worker sent them: each one's changes go to the
        mirror before the caller sees its answer."""
        while True:
            try:
                request_id, ok, value, changes, rows, fields = conn.recv()
            except (EOFError, OSError):
                self._lost("the session's worker process ended")
                return
            try:
                self._take(changes, rows, fields)
            except Exception as error:
                log.exception("session %s: a worker's changes could not be taken", self.session_id)
                ok, value = False, error
            with self._pending_lock:
                future = self._pending.pop(request_id, None)
            if future is None:
                continue
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)

    def _lost(self, why: str) -> None:
        with self._pending_lock:
            self._gone = why
            pending, self._pending = self._pending, {}
        for future in pending.values():
            future.set_exception(WorkerGoneError(why))

    def _submit(self, name: str, *args: Any) -> Future[Any]:
        if self._process is None and self._gone is None:
            self._start()
        future: Future[Any] = Future()
        with self._pending_lock:
            if self._gone is not None:
                raise WorkerGoneError(self._gone)
            request_id = next(self._ids)
            self._pending[request_id] = future
        try:
            with self._send_lock:
                assert self._conn is not None
                self._conn.send((request_id, name, args))
        except (OSError, ValueError):
            with self._pending_lock:
                self._pending.pop(request_id, None)
            raise WorkerGoneError("the session's worker process ended") from None
        return future

    def _call(self, name: str, *args: Any) -> Any:
        return self._submit(name, *args).result()

    # ------------------------------------------------------------ what SessionRun does

    def step(self, state: SessionState) -> StepOutcome:
        return self.step_batch(state, 0.0)

    def step_batch(self, state: SessionState, budget_s: float) -> StepOutcome:
        """Steps for up to ``budget_s`` (one at least); see ``_Worker._do_step``. A worker
        that has gone fails the run, saying so."""
        try:
            outcome: StepOutcome = self._call("step", state, budget_s)
        except WorkerGoneError as error:
            return StepOutcome(ended=SessionState.FAILED, error=str(error))
        return outcome

    def rebuild(self, cancelled: Any = lambda: False) -> bool:
        """Rebuild in the worker (``ResumedRun.rebuild``); ``cancelled`` is asked meanwhile."""
        future = self._submit("rebuild")
        told = False
        while True:
            try:
                return bool(future.result(timeout=0.1))
            except FutureTimeout:
                if not told and cancelled():
                    self._submit("cancel_rebuild")
                    told = True

    def capture_map(self, rebuild: bool) -> OccupancyGrid:
        grid: OccupancyGrid = self._call("capture", rebuild)
        return grid

    def stats(self) -> dict[str, Any]:
        return dict(self._stats)

    def finish(self, reason: FinishReason) -> None:
        if self.finish_reason is None:
            self.finish_reason = reason
        with contextlib.suppress(WorkerGoneError):
            self._call("finish", reason)

    def set_goal(self, goal: GoTo) -> None:
        self._call("set_goal", goal.goal_m, goal.settings)

    def cancel_goal(self, detail: str) -> None:
        with contextlib.suppress(WorkerGoneError):
            self._call("cancel_goal", detail)

    def goal_problem(self, goal: GoTo) -> str | None:
        problem: str | None = self._call("goal_problem", goal.goal_m, goal.settings)
        return problem

    def brake(self) -> bool:
        return False  # teleop sessions do not run in workers: nothing turns wheels by hand

    def release_robot(self) -> None:
        """A simulator or a replay holds no robot to let go of."""

    def close(self) -> None:
        """The worker closes its log and ends; the server's copy of the source closes."""
        try:
            if self._process is not None:
                self._submit("close").result(timeout=CLOSE_LIMIT_S)
        except (WorkerGoneError, FutureTimeout):
            pass
        finally:
            with self._pending_lock:
                self._gone = self._gone or "the session was closed"
            self._end_process()
            self.source.link.close()

    def _end_process(self) -> None:
        process, conn = self._process, self._conn
        if process is not None:
            process.join(timeout=5.0)
            if process.is_alive():
                process.kill()
                process.join(timeout=5.0)
        if conn is not None:
            conn.close()

    @property
    def pid(self) -> int | None:
        """The worker process's id, once it has started (for tests and benchmarks)."""
        return self._process.pid if self._process is not None else None
