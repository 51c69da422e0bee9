"""One run of a session: the opened source, the SLAM engine, the session's own log, the figures.

The source is the simulator (a SimLink on a world, driven by a policy), a real EV3
(an EV3Link, driven by a policy) or a recorded log played back through a ReplayLink
(no policy). One *step* is one scan: the link scans, the scan goes to the log and the
engine, the policy answers with moves, the link makes them.

This is plain synchronous code that tests call directly. The session (``session.py``)
keeps the state, runs steps in worker threads one at a time, and replaces the run
with a fresh one on reset.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from backend.explore.actions import Action
from backend.explore.policy import Policy
from backend.links.base import LinkError, RobotLink
from backend.logs.base import LogFormatError, LogHeader
from backend.logs.jsonl import LogWriter
from backend.service.live_view import LiveView
from backend.service.session_state import SessionState
from backend.sim.world import World
from backend.slam.engine import SlamEngine, SlamEstimate
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose, relative, wrap_angle
from backend.slam.settings import SlamSettings

log = logging.getLogger(__name__)

RATE_WINDOW_STEPS = 20  # scans per second is measured over the last this many steps


@dataclass(frozen=True)
class SessionConfig:
    """What a session was created with; stored as JSON and shown by the API."""

    world_id: str | None = None
    log_id: str | None = None
    particles: int = SlamSettings.particles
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
    world_id: str | None = None  # the catalogue id of ``world``, for the dashboard's image
    meta: dict[str, Any] = field(default_factory=dict)  # for the log header
    kind: str = "sim"  # "sim" | "replay" | "ev3": a replay that runs out has finished


SourceFactory = Callable[[], Source]


@dataclass(frozen=True)
class StepOutcome:
    """What a step did: the robot time it stands for, and the state the run ended in, if it did."""

    robot_dt_s: float = 0.0  # which the session's ``speed`` scales into wall time
    ended: SessionState | None = None  # finished, disconnected or failed
    error: str | None = None  # why it ended, for the user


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
        settings = SlamSettings.for_sensor(
            sensor,
            particles=config.particles,
            mode=config.mode,
            seed=config.seed,
            **({} if walls is None else {"rectilinear_walls": walls}),
        )
        self.engine = SlamEngine(sensor, settings)
        self.view = (
            view if view is not None else LiveView(settings.tile_size_cells, settings.resolution_m)
        )
        self.steps = 0
        world = source.world
        self._free_area_m2 = (
            float((~world.occupied).sum()) * world.resolution_m**2 if world is not None else 0.0
        )
        self.first_truth: Pose | None = world.start if world is not None else None
        self.last_truth: Pose | None = None
        self.last_position_error_m = math.nan
        self.last_ess = math.nan
        self.last_t = math.nan
        self.last_actions: list[Action] | None = None  # None: no step yet, or the policy is done
        self._step_ends: deque[float] = deque(maxlen=RATE_WINDOW_STEPS)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log_stream = log_path.open("w", encoding="utf-8")
        header = LogHeader(
            sensor=sensor,
            robot=source.link.robot,
            meta={**source.meta, "session": session_id, "seed": config.seed},
        )
        self._log = LogWriter(self._log_stream, header)

    def step(self, state: SessionState) -> StepOutcome:
        """One scan, engine update and policy decision; ``state`` is shown with the new figures.

        The run ends at the step limit, when the policy is done, when a replay runs out,
        when the robot goes away, or on an error (its traceback goes to the log).
        """
        link = self.source.link
        robot_time_before = link.robot_time_s
        try:
            observation = link.scan()
        except LinkError as error:
            if self.source.kind == "replay":  # the log has run out
                return StepOutcome(ended=SessionState.FINISHED, error=str(error))
            return self._disconnected(error)
        except LogFormatError as error:
            log.warning("session %s failed: the log cannot be replayed: %s", self.session_id, error)
            return StepOutcome(
                ended=SessionState.FAILED, error=f"the log cannot be replayed: {error}"
            )
        try:
            self._log.write(observation)
            estimate = self.engine.update(observation)
        except Exception as error:  # a bug must not take the server down with it
            return self._failed(error)
        self.steps += 1
        self._step_ends.append(time.monotonic())
        self._record_estimate(observation, estimate, state)
        try:
            policy = self.source.policy
            actions = policy.decide(observation) if policy is not None else []
            for action in actions or []:
                action.apply(link)
        except LinkError as error:  # the robot went away mid-move: it can be resumed
            self.last_actions = []
            return self._disconnected(error)
        except Exception as error:
            return self._failed(error)
        self.last_actions = actions
        robot_dt_s = _elapsed_s(robot_time_before, link.robot_time_s)
        if actions is None or self.steps >= self.config.max_steps:
            return StepOutcome(robot_dt_s, ended=SessionState.FINISHED)
        return StepOutcome(robot_dt_s)

    def _disconnected(self, error: LinkError) -> StepOutcome:
        log.warning("session %s: the robot went away: %s", self.session_id, error)
        return StepOutcome(ended=SessionState.DISCONNECTED, error=str(error))

    def _failed(self, error: Exception) -> StepOutcome:
        log.error("session %s failed in a step", self.session_id, exc_info=error)
        return StepOutcome(ended=SessionState.FAILED, error=f"{type(error).__name__}: {error}")

    def _record_estimate(
        self, observation: Observation, estimate: SlamEstimate, state: SessionState
    ) -> None:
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
        link = self.source.link
        if self.source.kind == "ev3":  # a real robot: is it there right now?
            stats["link_connected"] = link.connected
            stats["link_error"] = link.last_error
        world = self.source.world
        if world is not None:
            free_m2 = self._free_area_m2
            stats["position_error_m"] = self.last_position_error_m
            stats["coverage"] = min(1.0, known_m2 / free_m2) if free_m2 > 0 else math.nan
            stats["bumps"] = link.bumps
        return stats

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
