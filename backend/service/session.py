"""A session: one source of observations, a policy, the SLAM engine and the session's own log.

The source is the simulator (a SimLink on a world, driven by a policy) or a
recorded log played back through a ReplayLink (no policy). One *step* is one
scan: the link scans, the scan goes to the log and the engine, the policy
answers with moves, the link makes them.

The synchronous core (:meth:`Session.step_blocking`, :meth:`Session.reset_blocking`,
:meth:`Session.write_snapshot`) is plain code that tests call directly. The
asynchronous controls (:meth:`start`, :meth:`pause`, :meth:`step`, :meth:`stop`,
:meth:`reset`) run the core in worker threads, so the event loop keeps serving
requests and WebSocket viewers while several sessions compute.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any, TypeVar

import numpy as np

from backend.explore.actions import Action
from backend.explore.policy import Policy
from backend.explore.teleop import TeleopPolicy, command_for_key
from backend.files import write_atomic
from backend.links.base import LinkError, RobotLink
from backend.logs.base import LogFormatError, LogHeader
from backend.logs.jsonl import LogWriter
from backend.service.live_view import LiveView
from backend.service.snapshots import QUADTREE_FILE, export_files, zip_files
from backend.service.storage import SessionRecord, Storage
from backend.sim.world import World
from backend.slam.engine import SlamEngine, SlamSettings
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose, relative, wrap_angle

_T = TypeVar("_T")
STATES = ("created", "running", "paused", "finished", "disconnected", "failed")
ACTIVE_STATES = frozenset({"created", "running", "paused", "disconnected"})
"""States a run can go on from (a disconnected robot can be started again)."""
RATE_WINDOW_STEPS = 20  # scans per second is measured over the last this many steps


class ControlError(RuntimeError):
    """A control that does not fit the session's state; ``status`` is the HTTP status."""

    def __init__(self, detail: str, status: int = 409) -> None:
        super().__init__(detail)
        self.detail = detail
        self.status = status


@dataclass(frozen=True)
class SessionConfig:
    """What a session was created with; stored as JSON and shown by the API."""

    world_id: str | None = None
    log_id: str | None = None
    particles: int = 100
    mode: str = "rbpf"
    rectilinear_walls: bool | None = None  # None: the sensor's default (SlamSettings.for_sensor)
    policy: str | None = "wall-follow"  # None for replay
    seed: int = 1
    max_steps: int = 1000
    speed: float = 0.0  # real-time factor; 0 = as fast as possible
    sensor: str = "ir"
    source: str = "sim"  # "sim" | "log" | "ev3"
    ev3_host: str | None = None  # the agent's address (its token is never stored)
    ev3_port: int | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SessionConfig:
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        return cls(**known)


@dataclass
class Source:
    """An opened source: the link, and in the simulator the world and the policy."""

    link: RobotLink
    policy: Policy | None
    world: World | None = None
    world_id: str | None = (
        None  # the catalogue id of ``world``, for the dashboard to fetch its image
    )
    meta: dict[str, Any] = field(default_factory=dict)  # for the log header
    kind: str = "sim"  # "sim" | "replay" | "ev3": a replay that runs out has finished


SourceFactory = Callable[[], Source]


class Session:
    """One live run; see the module docstring."""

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
    ) -> None:
        self.id = session_id
        self.config = config
        self._open_source = open_source
        self._storage = storage
        self.snapshot_interval_s = snapshot_interval_s
        self.created = created if created is not None else time.time()
        self.updated = self.created
        self.state = "created"
        self.error: str | None = None
        self.snapshot_at: float | None = None
        self.speed = config.speed
        self._executor = executor  # the manager's session workers; None: asyncio's default pool
        self.closed = False  # deleted (or the server is stopping): viewers disconnect
        self.closed_reason = ""
        self._lock = threading.RLock()  # the engine, the link and the log: one step at a time
        self._task: asyncio.Task[None] | None = None
        self._control_lock = asyncio.Lock()  # one control at a time (binds to a loop on first wait)
        self._wake: asyncio.Event | None = None
        self._listeners: list[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = []
        self._log_stream: IO[str] | None = None
        self._open_run()

    # ------------------------------------------------------------------ the run

    def _open_run(self) -> None:
        """A fresh source, engine and log (at creation and on reset)."""
        old = getattr(self, "source", None)
        if old is not None:  # an EV3 agent takes one controller at a time: let go first
            with contextlib.suppress(Exception):
                old.link.close()
        source = self._open_source()
        self.source = source
        sensor = source.link.sensor
        walls = self.config.rectilinear_walls
        settings = SlamSettings.for_sensor(
            sensor,
            particles=self.config.particles,
            mode=self.config.mode,
            seed=self.config.seed,
            **({} if walls is None else {"rectilinear_walls": walls}),
        )
        self.engine = SlamEngine(sensor, settings)
        if not hasattr(self, "view"):
            self.view = LiveView(settings.tile_size_cells, settings.resolution_m)
        else:
            self.view.reset(self.state)
        self.steps = 0
        world = source.world
        self._free_area_m2 = (
            float((~world.occupied).sum()) * world.resolution_m**2 if world is not None else 0.0
        )
        self.first_truth: Pose | None = source.world.start if source.world is not None else None
        self.last_truth: Pose | None = None
        self.last_position_error_m = math.nan
        self.last_ess = math.nan
        self.last_t = math.nan
        self._last_actions: list[Action] | None = None
        self._step_ends: deque[float] = deque(maxlen=RATE_WINDOW_STEPS)
        log_path = self._storage.session_log_path(self.id)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        if self._log_stream is not None:
            self._log_stream.close()
        self._log_stream = log_path.open("w", encoding="utf-8")
        header = LogHeader(
            sensor=sensor,
            robot=source.link.robot,
            meta={**source.meta, "session": self.id, "seed": self.config.seed},
        )
        self._log = LogWriter(self._log_stream, header)

    @property
    def is_teleop(self) -> bool:
        return isinstance(self.source.policy, TeleopPolicy)

    def step_blocking(self) -> float:
        """One scan, engine update and policy decision; returns the robot time it took (s).

        Ends the run (state finished / disconnected / failed) at the step limit,
        when the policy is done, when a replay runs out, or on an error.
        """
        with self._lock:
            if self.state not in ACTIVE_STATES:
                return 0.0
            link = self.source.link
            try:
                observation = link.scan()
            except LinkError as error:
                ended = "finished" if self.source.kind == "replay" else "disconnected"
                self._finish(ended, str(error))
                return 0.0
            except LogFormatError as error:
                self._finish("failed", f"the log cannot be replayed: {error}")
                return 0.0
            try:
                self._log.write(observation)
                estimate = self.engine.update(observation)
            except Exception as error:  # a bug must not take the server down with it
                self._finish("failed", f"{type(error).__name__}: {error}")
                return 0.0
            self.steps += 1
            self._step_ends.append(time.monotonic())
            previous_t = self.last_t
            self._record_estimate(observation, estimate)
            try:
                policy = self.source.policy
                actions = policy.decide(observation) if policy is not None else []
                for action in actions or []:
                    action.apply(link)
            except LinkError as error:  # the robot went away mid-move: it can be resumed
                self._last_actions = []
                self._finish("disconnected", str(error))
                return 0.0
            except Exception as error:
                self._finish("failed", f"{type(error).__name__}: {error}")
                return 0.0
            self._last_actions = actions
            if actions is None or self.steps >= self.config.max_steps:
                self._finish("finished", None)
            return self._robot_dt_s(observation, previous_t)

    def _robot_dt_s(self, observation: Observation, previous_t: float) -> float:
        """Robot time this step stands for, which ``speed`` scales into wall time."""
        if self.source.kind == "sim":  # the scan and the moves, by the virtual EV3's clock
            ev3 = getattr(self.source.link, "ev3", None)
            return max(0.0, float(ev3.time_s) - observation.t) if ev3 is not None else 0.0
        if self.source.kind == "replay" and math.isfinite(previous_t):
            return max(0.0, observation.t - previous_t)  # as the log was recorded
        return 0.0  # a real robot takes its own time

    def _record_estimate(self, observation: Observation, estimate: Any) -> None:
        self.last_ess = float(estimate.effective_sample_size)
        self.last_t = float(observation.t)
        truth_map = None
        if observation.truth is not None:
            if self.first_truth is None:
                self.first_truth = observation.truth
            truth = Pose(*observation.truth)
            self.last_truth = truth
            # The map frame is the first pose: estimate in the world = first truth ⊕ estimate.
            world_estimate = compose(self.first_truth, estimate.best_pose)
            self.last_position_error_m = math.hypot(
                world_estimate.x - truth.x, world_estimate.y - truth.y
            )
            in_map = relative(self.first_truth, truth)
            truth_map = (in_map.x, in_map.y, wrap_angle(in_map.theta))
        self.view.apply(estimate, truth_map)
        self.view.set_status(self.state, self.stats())

    def _finish(self, state: str, error: str | None) -> None:
        """End the run, but only after its final snapshot is saved: whoever sees the
        final state can download the final map."""
        try:
            self.write_snapshot(final=(state, error))
        except Exception as snapshot_error:
            error = (
                f"{error + '; ' if error else ''}the final map could not be saved: {snapshot_error}"
            )
        self._end(state, error)

    def _end(self, state: str, error: str | None) -> None:
        self.state = state
        self.error = error
        self.updated = time.time()
        self.view.set_status(state, self.stats())

    def stats(self) -> dict[str, Any]:
        """Figures for the API and the frames; NaN where not known (yet)."""
        ends = self._step_ends
        rate = (
            (len(ends) - 1) / (ends[-1] - ends[0])
            if len(ends) >= 2 and ends[-1] > ends[0]
            else math.nan
        )
        known_m2 = self.view.known_area_m2()
        stats: dict[str, Any] = {
            "steps": self.steps,
            "scans_per_s": rate,
            "effective_sample_size": self.last_ess,
            "particles": self.config.particles,
            "robot_time_s": self.last_t,
            "known_area_m2": known_m2,
            "right_angle_confidence": self.engine.right_angle_confidence,  # None: prior off
        }
        connected = getattr(self.source.link, "connected", None)
        if isinstance(connected, bool):  # a real robot: is it there right now?
            stats["link_connected"] = connected
            stats["link_error"] = getattr(self.source.link, "last_error", None)
        world = self.source.world
        if world is not None:
            free_m2 = self._free_area_m2
            stats["position_error_m"] = self.last_position_error_m
            stats["coverage"] = min(1.0, known_m2 / free_m2) if free_m2 > 0 else math.nan
            stats["bumps"] = int(getattr(self.source.link, "bump_count", 0))
        return stats

    def reset_blocking(self) -> None:
        """Start over with the same settings: new engine, robot back at the start, new log."""
        with self._lock:
            self.state = "created"
            self.error = None
            self._open_run()
            self.updated = time.time()
            self.view.set_status(self.state, self.stats())

    def teleop(self, command: str) -> None:
        """Queue a teleop command (forward/back/left/right or W/A/S/D); ``stop`` drops the queue."""
        policy = self.source.policy
        if not isinstance(policy, TeleopPolicy):
            raise ControlError(
                "this session is not driven by teleop; create one with policy 'teleop'"
            )
        if command.strip().lower() == "stop":
            with self._lock:
                # TeleopPolicy has no clear(); its decide() ignores the observation, so
                # playing the queue into nothing empties it.
                idle = Observation(0.0, Pose(0.0, 0.0, 0.0), np.zeros(0))
                while policy.pending:
                    policy.decide(idle)
                with contextlib.suppress(LinkError):  # nothing to stop on a lost robot
                    self.source.link.stop()
        else:
            try:
                name = command_for_key(command)
            except ValueError as error:
                raise ControlError(str(error), status=422) from None
            policy.push(name)
        if self._wake is not None:
            self._wake.set()

    def close(self, reason: str = "the session was deleted") -> None:
        """Release the link and the log; viewers are told the session is gone, and why."""
        self.closed_reason = reason
        self.closed = True
        self._notify()
        with self._lock:
            self.source.link.close()
            if self._log_stream is not None:
                self._log_stream.close()
                self._log_stream = None

    # -------------------------------------------------------------- snapshots

    def write_snapshot(self, final: tuple[str, str | None] | None = None) -> float:
        """Write the map exports, a zip of them and the stats (each file atomic); returns the time.

        ``snapshot_at`` in storage is set only after every file is in place, so a
        crash mid-snapshot leaves the previous, complete one described correctly.
        ``final`` is the (state, error) the run is ending with.

        While running, the snapshot is the live map (its cost is bounded by the
        map's size); otherwise the map rebuilt along the best trajectory, exactly
        what the offline runner exports (its cost grows with the steps).
        """
        with self._lock:
            state, error = final if final is not None else (self.state, self.error)
            stats = _jsonable(self.stats())
            if self.steps == 0:
                self._storage.update_session(self.id, state=state, steps=0, stats=stats)
                return time.time()
            rebuild = final is not None or self.state != "running"
            if rebuild:  # the live map too: viewers then see what the files hold
                self.view.apply_tiles(self.engine.settle_free_space())
            files = export_files(self.engine.best_map(rebuild=rebuild), with_quadtree=rebuild)
            folder = self._storage.session_map_dir(self.id)
            if not rebuild:  # no tree older than the other files
                (folder / QUADTREE_FILE).unlink(missing_ok=True)
            for name, data in files.items():
                write_atomic(folder / name, data)
            write_atomic(folder / "map.zip", zip_files(files))
            saved_at = time.time()
            write_atomic(
                folder / "stats.json",
                json.dumps({**stats, "saved_at": saved_at}, indent=1).encode(),
            )
            self.snapshot_at = saved_at
            self._storage.update_session(
                self.id,
                state=state,
                steps=self.steps,
                stats=stats,
                error=error,
                clear_error=error is None,
                snapshot_at=saved_at,
            )
            return saved_at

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
                "rectilinear_walls": self.engine.settings.rectilinear_walls,  # in effect
            },
            state=self.state,
            steps=self.steps,
            stats=_jsonable(self.stats()),
            error=self.error,
            snapshot_at=self.snapshot_at,
            created=self.created,
            updated=self.updated,
        )

    def world_placement(self) -> dict[str, Any] | None:
        """Where the world image lies under the map, for the snapshot frame (simulator and
        replays of simulator logs recorded in a world this server has)."""
        world, world_id = self.source.world, self.source.world_id
        if world is None or world_id is None or self.first_truth is None:
            return None
        return {
            "id": world_id,
            "image_url": f"/api/worlds/{world_id}/image",
            "resolution_m": world.resolution_m,
            "origin": list(world.origin),
            "width_px": world.cols,
            "height_px": world.rows,
            # The SLAM map frame's pose in the world: world point = map_to_world ⊕ map point.
            "map_to_world": list(self.first_truth),
        }

    # --------------------------------------------------------- asynchronous controls

    def link_changed(self, connected: bool, reason: str | None) -> None:
        """Called by a robot link's thread when the robot goes away or comes back."""
        self.view.set_status(self.state, self.stats())
        self._notify()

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

    @property
    def running(self) -> bool:
        return self.state == "running"

    async def start(self) -> None:
        async with self._control_lock:
            await self._start()

    async def _start(self) -> None:
        if self.state == "running":
            return
        if self.state not in ("created", "paused", "disconnected"):
            raise ControlError(
                f"the session is {self.state}; reset it to run again, or create a new one"
            )
        self.state = "running"
        self.updated = time.time()
        self.view.set_status(self.state, self.stats())
        self._storage.update_session(self.id, state="running")
        self._wake = asyncio.Event()
        self._task = asyncio.create_task(self._run(), name=f"session {self.id}")
        self._notify()

    async def pause(self) -> None:
        async with self._control_lock:
            await self._pause()

    async def _pause(self) -> None:
        if self.state != "running":
            raise ControlError(f"the session is {self.state}, not running")
        self.state = "paused"
        self.updated = time.time()
        await self._join()
        self.view.set_status(self.state, self.stats())
        await self._in_worker(self.write_snapshot)
        self._notify()

    async def step(self) -> None:
        async with self._control_lock:
            await self._step()

    async def _step(self) -> None:
        if self.state == "running":
            raise ControlError("the session is running; pause it before stepping")
        if self.state not in ("created", "paused", "disconnected"):
            raise ControlError(f"the session is {self.state}; reset it to step again")
        self.state = "paused"
        await self._in_worker(self.step_blocking)
        self.view.set_status(self.state, self.stats())
        await self._in_worker(self.write_snapshot)
        self._notify()

    async def stop(self) -> None:
        async with self._control_lock:
            await self._stop()

    async def _stop(self) -> None:
        """End the run and keep its results (state finished)."""
        if self.state not in ACTIVE_STATES:
            return
        self.state = "finished"
        self.updated = time.time()
        await self._join()
        self.view.set_status(self.state, self.stats())
        await self._in_worker(self.write_snapshot)
        self._notify()

    async def reset(self) -> None:
        async with self._control_lock:
            await self._reset()

    async def _reset(self) -> None:
        if self.state == "running":
            self.state = "paused"
            await self._join()
        await self._in_worker(self.reset_blocking)
        self._storage.update_session(self.id, state="created", steps=0, clear_error=True)
        self._notify()

    def set_speed(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed >= 0):
            raise ControlError("speed is a real-time factor >= 0 (0: as fast as possible)", 422)
        self.speed = speed
        if self._wake is not None:
            self._wake.set()

    async def _in_worker(self, function: Callable[[], _T]) -> _T:
        """Run engine and robot work off the event loop, so the server keeps answering."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, function)

    async def wait_stopped(self) -> None:
        """Wait until the run loop has ended (and, if it ended by itself, saved its snapshot)."""
        task = self._task
        if task is not None:
            await asyncio.shield(task)

    async def _join(self) -> None:
        task, self._task = self._task, None
        if self._wake is not None:
            self._wake.set()
        if task is not None and task is not asyncio.current_task():
            await task

    async def _run(self) -> None:
        """Step while running, pacing by robot time / speed, snapshotting on schedule."""
        last_saved = time.monotonic()
        write_s = 0.0
        try:
            while self.state == "running":
                assert self._wake is not None
                self._wake.clear()  # set again by pause/stop/reset, teleop and speed changes
                if self._teleop_idle():
                    await self._wait_for_wake()
                    continue
                started = time.monotonic()
                robot_dt = await self._in_worker(self.step_blocking)
                self._notify()
                now = time.monotonic()
                if self.state == "running" and now - last_saved >= max(
                    0.0, self.snapshot_interval_s - 2 * write_s - (now - started)
                ):
                    await self._in_worker(self.write_snapshot)
                    write_s = time.monotonic() - now
                    last_saved = time.monotonic()
                if self.speed > 0 and robot_dt > 0:
                    await self._sleep(robot_dt / self.speed - (time.monotonic() - started))
                else:
                    await asyncio.sleep(0)  # let requests and viewers in between steps
            if self._task is asyncio.current_task():
                # Ended by itself (step limit, policy done, replay exhausted, error), after
                # its final snapshot; pause, stop and reset write theirs after joining.
                self._task = None
        except Exception as error:  # keep the server alive and say what happened
            self._end("failed", f"{type(error).__name__}: {error}")
            with contextlib.suppress(Exception):
                await self._in_worker(self.write_snapshot)
        finally:
            self._notify()

    async def _sleep(self, delay_s: float) -> None:
        """Wait for the pace, but wake at once on pause, stop or a speed change."""
        if delay_s <= 0 or self._wake is None or self.state != "running":
            await asyncio.sleep(0)
            return
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._wake.wait(), timeout=delay_s)

    def _teleop_idle(self) -> bool:
        """A teleop session scans only when a command waits or one has just been played."""
        policy = self.source.policy
        return (
            isinstance(policy, TeleopPolicy)
            and self.steps > 0
            and not self._last_actions
            and not policy.pending
        )

    async def _wait_for_wake(self) -> None:
        assert self._wake is not None
        await self._wake.wait()


def _jsonable(stats: dict[str, Any]) -> dict[str, Any]:
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in stats.items()
    }


def session_files_exist(storage: Storage, session_id: str) -> bool:
    return (storage.session_map_dir(session_id) / "map.pgm").is_file()


def map_file_path(storage: Storage, session_id: str, name: str) -> Path:
    if name == "log.jsonl":
        return storage.session_log_path(session_id)
    return storage.session_map_dir(session_id) / name
