"""One run of a session: the opened source, the SLAM engine, the session's own log, the figures.

The source is the simulator (a SimLink on a world, driven by a policy), a real EV3
(an EV3Link, driven by a policy) or a recorded log played back through a ReplayLink
(no policy). One *step* is one scan: the link scans, the scan goes to the log and the
engine, the policy answers with moves, the link makes them. A goal the user picked on the
map (``go_to``) overrides the policy until it is reached, found unreachable or cancelled;
then the policy goes on.

This is plain synchronous code that tests call directly. The session (``session.py``)
keeps the state, runs steps in worker threads one at a time, and replaces the run
with a fresh one on reset.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

from backend.explore.actions import Action
from backend.explore.go_to import GoalStatus, GoTo
from backend.explore.policy import Policy
from backend.explore.slam_view import SlamView
from backend.explore.teleop import TeleopPolicy
from backend.links.base import LinkError, RobotLink
from backend.logs.base import START_KEY, LogFormatError, LogHeader
from backend.logs.jsonl import LogWriter
from backend.service.disk_space import is_disk_full
from backend.service.live_view import LiveView
from backend.service.session_state import FinishReason, SessionState
from backend.sim.coverage import ReachableFloor, coverage, reachable_floor
from backend.sim.world import World
from backend.slam.engine import ORIGIN, SlamEngine, SlamEstimate
from backend.slam.grid_map import OccupancyGrid
from backend.slam.live_map import ChangedTile
from backend.slam.observation import Observation
from backend.slam.pose import Pose, relative, wrap_angle
from backend.slam.settings import UPDATE_THRESHOLDS, SlamSettings

log = logging.getLogger(__name__)

RATE_WINDOW_STEPS = 20  # scans per second is measured over the last this many steps
# The steps measure the live map's coverage (a pass over the map and the floor) at most once
# per interval, and at most this share of the time (a 4096² world's floor takes a second).
COVERAGE_INTERVAL_S = 1.0
COVERAGE_TIME_SHARE = 0.05
# The live map's changed tiles cost more than a filter step, and viewers are drawn a few dozen
# times a second at most: while steps come faster, they are pulled from the engine at most
# once per interval (each pull brings everything since the last), and at once when the run
# may stand still after a step (a single step, a teleop run waiting for a key).
TILE_PULL_INTERVAL_S = 0.05


@dataclass(frozen=True)
class SessionConfig:
    """What a session was created with; stored as JSON and shown by the API."""

    world_id: str | None = None
    log_id: str | None = None
    particles: int = SlamSettings.particles
    mode: str = "rbpf"
    rectilinear_walls: bool | None = None  # None: the sensor's default (SlamSettings.for_sensor)
    policy: str | None = "explore"  # None for replay
    seed: int = 1
    max_steps: int = 1000
    speed: float = 0.0  # real-time factor; 0 = as fast as possible
    sensor: str = "ir"
    source: str = "sim"  # "sim" | "log" | "ev3"
    ev3_host: str | None = None  # the agent's address (its token is never stored)
    ev3_port: int | None = None
    # A robot whose link dropped while the session ran: run on by itself once it is back.
    auto_resume: bool = True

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
    world_id: str | None = None  # the catalogue id of ``world``, for the dashboard's image
    meta: dict[str, Any] = field(default_factory=dict)  # for the log header
    kind: str = "sim"  # "sim" | "replay" | "ev3": a replay that runs out has finished
    recorded_start: Pose | None = None  # a replayed log's first pose in its world, if it says
    replay_path: Path | None = None  # the replayed log's file (a worker process opens it again)

    @property
    def start_pose(self) -> Pose | None:
        """The robot's first pose in the world, where known: the SLAM map starts there, so
        that the map lies on the world image (docs/formats.md). The simulator starts the
        robot at the world's start pose; a log says where it was recorded, or nothing."""
        if self.kind == "sim" and self.world is not None:
            return self.world.start
        return self.recorded_start


SourceFactory = Callable[[], Source]


DISK_FULL_PAUSE = (
    "the disk under the data directory is full, so the session paused (its log and map are "
    "kept whole); free space or delete other sessions, then Start carries on"
)


@dataclass(frozen=True)
class StepOutcome:
    """What a step did: the robot time it stands for, and the state the run ended in, if it did."""

    robot_dt_s: float = 0.0  # which the session's ``speed`` scales into wall time
    ended: SessionState | None = None  # finished, disconnected or failed
    error: str | None = None  # what went wrong, for the user (disconnected, failed)
    reason: FinishReason | None = None  # why it finished
    disk_full: bool = False  # paused: the log could not be written (the step is not taken)
    link_lost: bool = False  # disconnected as the robot's link was down (not a robot's error)


class SessionRun:
    """The source, engine and log of one run, and the figures the API and the frames show."""

    def __init__(
        self,
        session_id: str,
        config: SessionConfig,
        source: Source,
        log_path: Path,
        view: LiveView | None = None,
    ) -> None:
        """``view`` is the live view to draw in; None: a new one sized for this run's map (a
        reset passes the old one on, so that viewers stay connected)."""
        self.session_id = session_id
        self.config = config
        self.source = source
        sensor = source.link.sensor
        walls = config.rectilinear_walls
        # The simulator and an EV3 stop to scan after each move: every scan counts, whatever
        # the sensor. A replayed laser log keeps the laser's update thresholds.
        each_move = UPDATE_THRESHOLDS["ev3"]
        settings = SlamSettings.for_sensor(
            sensor,
            particles=config.particles,
            mode=config.mode,
            seed=config.seed,
            **({} if walls is None else {"rectilinear_walls": walls}),
            **(
                {}
                if source.kind == "replay"
                else {"min_travel_m": each_move.travel_m, "min_turn_rad": each_move.turn_rad}
            ),
        )
        start = source.start_pose
        self.engine = SlamEngine(sensor, settings, start if start is not None else ORIGIN)
        self.view = (
            view if view is not None else LiveView(settings.tile_size_cells, settings.resolution_m)
        )
        self.steps = 0
        world = source.world
        # The map frame's pose in the world (world point = map_to_world ⊕ map point): the
        # identity when the engine starts at the true start pose. A replay of a simulator log
        # that does not record its start maps from its first pose, which is the world's start
        # pose or else the first true pose; None until known.
        self.map_to_world: Pose | None = (
            ORIGIN if start is not None else (world.start if world is not None else None)
        )
        self._floor: ReachableFloor | None = None  # the world's reachable floor, made on first use
        self._coverage = 0.0 if world is not None else math.nan  # nothing is known yet
        self._coverage_due = -math.inf  # time.monotonic() from which a step measures again
        self.last_truth: Pose | None = None
        self.last_best_pose: Pose | None = None  # the best particle's, after the last scan
        # The goal being driven to, or the last one (arrived, unreachable, cancelled) until
        # the next; read by the step's worker thread, replaced from the event loop.
        self.goal: GoTo | None = None
        self.last_position_error_m = math.nan
        self.last_ess = math.nan
        self.last_t = math.nan
        self.last_actions: list[Action] | None = None  # None: no step yet, or the policy is done
        self.finish_reason: FinishReason | None = None  # set when the run finishes
        self._released = False  # the robot was let go (release_robot)
        self._motion_lock = threading.Lock()  # the phase and the brake: a step and a stop
        self._phase: str | None = None  # "scanning" or "moving" while a step waits on the robot
        self._brakes = 0  # stops so far: one since a step decided its moves drops them
        self._step_ends: deque[float] = deque(maxlen=RATE_WINDOW_STEPS)
        self._tiles_due = -math.inf  # time.monotonic() from which a step pulls the tiles again
        self._tiles_pending = False  # a step since the last pull changed the map unseen
        meta = {**source.meta, "session": session_id, "seed": config.seed}
        if start is not None:  # a replay of this session's log maps in the same frame
            meta[START_KEY] = list(start)
        header = LogHeader(sensor=sensor, robot=source.link.robot, meta=meta)
        self._log_stream, self._log = self._open_log(log_path, header)

    def _open_log(self, log_path: Path, header: LogHeader) -> tuple[IO[str], LogWriter]:
        """A new log for this run; a run rebuilt after a restart appends to its own instead
        (``session_restore``), so that the log stays one replayable run."""
        log_path.parent.mkdir(parents=True, exist_ok=True)
        stream = log_path.open("w", encoding="utf-8")
        return stream, LogWriter(stream, header)

    def step(self, state: SessionState) -> StepOutcome:
        """One scan, engine update and policy decision; ``state`` is shown with the new figures.

        The run finishes when the policy is done (explored), at the step limit, or when a
        replay runs out (end of log); it ends when the robot goes away, or on an error (its
        traceback goes to the log). The policy sees the estimate of this step's scan.
        """
        with self._motion_lock:
            self._phase = "scanning"
        try:
            return self._step(state)
        finally:
            with self._motion_lock:
                self._phase = None

    def _step(self, state: SessionState) -> StepOutcome:
        link = self.source.link
        robot_time_before = link.robot_time_s
        try:
            observation = link.scan()
        except LinkError as error:
            if self.source.kind == "replay":  # the log has run out: the normal end of a replay
                return self._finished(FinishReason.LOG_ENDED)
            return self._disconnected(error, state)
        except LogFormatError as error:
            log.warning("session %s failed: the log cannot be replayed: %s", self.session_id, error)
            return StepOutcome(
                ended=SessionState.FAILED, error=f"the log cannot be replayed: {error}"
            )
        try:
            self._log.write(observation)
        except OSError as error:
            if not is_disk_full(error):
                return self._failed(error)
            # The engine has not seen this scan: the run pauses where the log ends.
            log.warning("session %s paused: the disk is full", self.session_id)
            return StepOutcome(ended=SessionState.PAUSED, error=DISK_FULL_PAUSE, disk_full=True)
        try:
            estimate = self.engine.update(observation)
        except Exception as error:  # a bug must not take the server down with it
            return self._failed(error)
        self.steps += 1
        self._step_ends.append(time.monotonic())
        self._record_estimate(observation, estimate, state)
        try:
            policy = self.source.policy
            slam = SlamView.of(self.engine, estimate)  # builds the live map only if asked to
            brakes = self._brakes  # a stop from now on drops the moves decided here
            actions: list[Action] | None = self._drive_to_goal(slam, state)
            if actions is None:
                actions = [] if policy is None else policy.decide(observation, slam)
                if isinstance(policy, TeleopPolicy):  # what it plays now, for the viewers
                    self.view.set_status(state, self.stats())
            for action in actions or []:
                if not self._begin_motion(brakes):
                    break  # a stop came (brake): the moves not begun are dropped
                action.apply(link)
        except LinkError as error:  # the robot went away mid-move: it can be resumed
            self.last_actions = []
            return self._disconnected(error, state)
        except Exception as error:
            return self._failed(error)
        self.last_actions = actions
        if state is not SessionState.RUNNING or not actions:
            self.publish_tiles()  # the next step may be a while: the viewers see this map now
        robot_dt_s = _elapsed_s(robot_time_before, link.robot_time_s)
        if actions is None:
            return self._finished(FinishReason.EXPLORED, robot_dt_s)
        if self.steps >= self.config.max_steps:
            return self._finished(FinishReason.STEP_LIMIT, robot_dt_s)
        return StepOutcome(robot_dt_s)

    # ------------------------------------------------------------------ braking

    def _begin_motion(self, brakes: int) -> bool:
        """Before each move of a step: False once a stop has come since its moves were
        decided (``brakes`` was the count of stops then)."""
        with self._motion_lock:
            if self._brakes != brakes:
                return False
            self._phase = "moving"
            return True

    def brake(self) -> bool:
        """A teleop ``stop``, from any thread, at once: the moves already decided and not yet
        begun are dropped (a command after the stop plays as usual). Returns whether a move
        is under way, which the caller then cuts short with ``link.stop()`` (that waits for
        the robot). A scan under way is left to finish: it turns no wheel, and the map needs
        it (stopping it would make the link take it again)."""
        with self._motion_lock:
            self._brakes += 1
            return self._phase == "moving"

    def finish(self, reason: FinishReason) -> None:
        """Say why the run finished; the first reason stands (a stop while the last step
        finishes the run by itself is a stop)."""
        if self.finish_reason is None:
            self.finish_reason = reason
        self.cancel_goal(f"the session finished ({self.finish_reason})")

    # ------------------------------------------------------------------ the goal

    def set_goal(self, goal: GoTo) -> None:
        """Drive to ``goal`` from the next step on, instead of any goal before it."""
        if self.goal is not None:
            self.goal.cancel("replaced by a new goal")
        self.goal = goal
        self.view.set_goal_path(None)

    def cancel_goal(self, detail: str) -> None:
        """Stop driving to the goal (if one is driven to); the policy goes on."""
        if self.goal is not None and self.goal.driving:
            self.goal.cancel(detail)
            self.view.set_goal_path(None)

    @property
    def goal_driving(self) -> bool:
        return self.goal is not None and self.goal.driving

    def goal_problem(self, goal: GoTo) -> str | None:
        """Why ``goal`` cannot be driven to on the map as it stands; None when it can, and
        before the first scan (then the first scan's map decides). Not during a step."""
        if self.last_best_pose is None:
            return None
        return goal.problem(self.last_best_pose, self.engine.best_map(rebuild=False))

    def _drive_to_goal(self, slam: SlamView, state: SessionState) -> list[Action] | None:
        """The goal's moves while it is being driven to; None: the policy decides (there is
        no goal, or it was cancelled while this step planned: a teleop command then plays
        at once). The step that finds the goal reached or unreachable makes no move, so
        the robot stands where the goal left it until the next scan."""
        goal = self.goal
        if goal is None or not goal.driving:
            return None
        actions = goal.next_actions(slam.best_pose, slam.live_map())
        path = goal.path
        self.view.set_goal_path(path.waypoints_m if path is not None and goal.driving else None)
        self.view.set_status(state, self.stats())
        return None if goal.status is GoalStatus.CANCELLED else actions

    def _finished(self, reason: FinishReason, robot_dt_s: float = 0.0) -> StepOutcome:
        self.finish(reason)
        return StepOutcome(robot_dt_s, ended=SessionState.FINISHED, reason=self.finish_reason)

    def _disconnected(self, error: LinkError, state: SessionState) -> StepOutcome:
        """The robot cannot do what was asked: its link is down (it reconnects by itself), or
        the robot said no. The error says which, and what happens next."""
        if self._released:  # let go on purpose (the session stopped): nothing went wrong
            return StepOutcome(ended=SessionState.DISCONNECTED, error=str(error))
        log.warning("session %s: the robot went away: %s", self.session_id, error)
        link = self.source.link
        if link.connected:
            return StepOutcome(ended=SessionState.DISCONNECTED, error=str(error))
        why = link.last_error or str(error)
        if self.config.auto_resume and state is SessionState.RUNNING:
            then = "the session runs on by itself once it is back"
        else:
            then = "Start carries on once it is back"
        return StepOutcome(
            ended=SessionState.DISCONNECTED,
            error=f"the link to the EV3 was lost ({why}); {then}",
            link_lost=True,
        )

    def _failed(self, error: Exception) -> StepOutcome:
        log.error("session %s failed in a step", self.session_id, exc_info=error)
        self.cancel_goal("the session failed")
        return StepOutcome(ended=SessionState.FAILED, error=f"{type(error).__name__}: {error}")

    def _record_estimate(
        self, observation: Observation, estimate: SlamEstimate, state: SessionState
    ) -> None:
        self.last_ess = float(estimate.effective_sample_size)
        self.last_best_pose = estimate.best_pose
        self.last_t = float(observation.t)
        truth_map = None
        if observation.truth is not None:
            truth = Pose(*observation.truth)
            self.last_truth = truth
            if self.map_to_world is None:  # an older log, and no world: its first pose
                self.map_to_world = truth
            in_map = truth if self.map_to_world == ORIGIN else relative(self.map_to_world, truth)
            best = estimate.best_pose
            self.last_position_error_m = math.hypot(best.x - in_map.x, best.y - in_map.y)
            truth_map = (in_map.x, in_map.y, wrap_angle(in_map.theta))
        tiles = self._pull_tiles() if time.monotonic() >= self._tiles_due else None
        self._tiles_pending = tiles is None
        self.view.apply(estimate, truth_map, tiles)
        self._measure_live_coverage()
        self.view.set_status(state, self.stats())

    def _pull_tiles(self) -> list[ChangedTile]:
        """The live map's tiles changed since the last pull (``engine.changed_tiles``)."""
        self._tiles_due = time.monotonic() + TILE_PULL_INTERVAL_S
        self._tiles_pending = False
        return self.engine.changed_tiles()

    def publish_tiles(self) -> None:
        """Give the viewers the tiles that steps since the last pull held back (between two
        steps; a pause or finish need not: settling the free space sends every tile)."""
        if self._tiles_pending:
            self.view.apply_tiles(self._pull_tiles())

    def _measure_live_coverage(self) -> None:
        """The live map's coverage, when due (see COVERAGE_INTERVAL_S)."""
        if self.source.world is None or time.monotonic() < self._coverage_due:
            return
        self._reachable_floor()  # made once, not timed
        started = time.monotonic()
        self._measure_coverage(self.engine.best_map(rebuild=False))
        took_s = time.monotonic() - started
        self._coverage_due = started + max(COVERAGE_INTERVAL_S, took_s / COVERAGE_TIME_SHARE)

    @property
    def settings(self) -> SlamSettings:
        """The engine's settings (what the record shows as in effect)."""
        return self.engine.settings

    def capture_map(self, rebuild: bool) -> OccupancyGrid:
        """What a snapshot reads between two steps: with ``rebuild``, the free space settled
        first (its redrawn tiles go to the viewers, so that they see what the files hold),
        then :meth:`snapshot_map`."""
        if rebuild:
            self.view.apply_tiles(self.engine.settle_free_space())
        return self.snapshot_map(rebuild)

    def snapshot_map(self, rebuild: bool) -> OccupancyGrid:
        """The map a snapshot writes (``engine.best_map``); the coverage figure is measured
        on it, so that stats.json says what the files hold."""
        grid = self.engine.best_map(rebuild=rebuild)
        self._measure_coverage(grid)
        return grid

    def _measure_coverage(self, grid: OccupancyGrid) -> None:
        """Coverage of ``grid`` (backend.sim.coverage), in the simulator and in replays of
        simulator logs whose world is known."""
        floor = self._reachable_floor()
        if floor is not None and self.map_to_world is not None:
            self._coverage = coverage(floor, grid, self.map_to_world)

    def _reachable_floor(self) -> ReachableFloor | None:
        """The world's reachable floor, made on first use (None without a world)."""
        world = self.source.world
        if self._floor is None and world is not None:
            self._floor = reachable_floor(world, self.source.link.robot.radius_m)
        return self._floor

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
            "finish_reason": self.finish_reason,  # None until the run finishes
            "goal": self.goal.report() if self.goal is not None else None,  # the last go-to
        }
        link = self.source.link
        if self.source.kind == "ev3":  # a real robot: is it there right now?
            stats["link_connected"] = link.connected
            stats["link_error"] = link.last_error
        policy = self.source.policy
        if isinstance(policy, TeleopPolicy):  # what the driver needs: is the robot busy?
            stats["teleop"] = {**policy.report(), "phase": self._phase}
        world = self.source.world
        if world is not None:
            stats["position_error_m"] = self.last_position_error_m
            stats["coverage"] = self._coverage  # of the last map measured (_measure_coverage)
            stats["bumps"] = link.bumps
        return stats

    def release_robot(self) -> None:
        """Let a real robot go for good (the run has ended): its motors stop, its link closes
        and never reconnects, and its agent is free for another controller at once. May run
        while a step waits on the robot: that step ends disconnected, which the session
        ignores. The simulator and a replay hold nothing to let go of."""
        if self.source.kind != "ev3" or self._released:
            return
        self._released = True
        try:
            self.source.link.close()
        except (LinkError, OSError):
            log.warning("session %s: the robot's link did not close cleanly", self.session_id)

    def close(self) -> None:
        """Release the link and close the log (also when the link fails to close)."""
        try:
            self.source.link.close()
        finally:
            self._log_stream.close()


def _elapsed_s(before: float | None, after: float | None) -> float:
    """Robot time between two readings of the robot's clock; 0 for a real robot, which has
    none to read (it takes its own time)."""
    if before is None or after is None:
        return 0.0
    return max(0.0, after - before)
