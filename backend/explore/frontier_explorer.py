"""Frontier exploration (Yamauchi 1997): drive to the frontier that is worth it, one step per scan.

Every call looks at the live SLAM map: coarsen it (``grid_view``, updated only
where the map changed since the last call: ``view_updates``), run one planning wavefront from the robot (``path_planning``), find the
frontiers (``frontiers``), and score each reachable one as explore_lite does,
``potential_scale * path cost - gain_scale * frontier length``. The robot
turns to face the first straight segment of the path to the best one and
drives at most ``max_step_m`` along it (``path_following``, which go-to
shares), so that it scans and replans often while the map fills in. A goal
is blacklisted when it neither gets closer nor lets the map grow for a few
steps, when moves towards it stop short (bumps), or when its frontier
survives scans from the goal itself; when no other goal is left and the map
has grown since, the blacklist is cleared and they are tried again. A forward
move that stopped short is followed by a short reverse, and a robot that stands
too close to a wall first backs off to free space. When no frontier the robot
can reach is left, exploration is done.

The robot frame is the SLAM map frame: poses and the map come from the SLAM
estimate (best particle), never from odometry alone.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from backend.explore.actions import Action, Move, Rotate
from backend.explore.frontiers import Frontier, find_frontiers
from backend.explore.grid_view import FREE, well_seen
from backend.explore.path_following import StepLimits, escape_step, step_along
from backend.explore.path_planning import GridPlanner, Path, Wavefront
from backend.explore.slam_view import SlamView
from backend.explore.view_updates import IncrementalView, planner_reach_m
from backend.slam.grid_map import OccupancyGrid
from backend.slam.observation import Observation
from backend.slam.pose import Pose


@dataclass(frozen=True)
class ExplorerSettings:
    """Tuning of the explorer; lengths in metres, costs in metres of (wall-weighted) path."""

    robot_radius_m: float = 0.07
    # Extra clearance the planner keeps beyond the radius (on top of its 1.4 cm bound for
    # points within a map cell); 2 cm closed the 28 cm gaps of the hexagon world at times.
    margin_m: float = 0.01
    # Straight moves keep this much more: the pose is off by a few centimetres at times, and
    # a long move drifts from its line; the centre line of a corridor has no such slack.
    shortcut_margin_m: float = 0.01
    view_cell_m: float = 0.04  # planning and frontier cells (the SLAM map is coarsened to these)
    # Share of a view cell's map cells that must be seen free before it stops being a frontier.
    complete_share: float = 0.7
    max_step_m: float = 0.2  # longest move between two scans
    min_step_m: float = 0.01  # shorter moves are not worth a command
    turn_tolerance_rad: float = math.radians(3.0)  # smaller heading errors are not turned away
    potential_scale: float = 1.0  # weight of the path cost
    gain_scale: float = 0.5  # weight of the frontier's length
    switch_bonus_m: float = 0.1  # keep the current goal unless another scores this much better
    goal_tolerance_m: float = 0.15  # a goal that moved less than this is the same goal
    arrived_m: float = 0.04  # closer than this, the robot stands on its goal
    # On its goal with the frontier still there, turn by half the turret's 10 degree beam
    # spacing once: the next scan's rays fall between the last one's.
    arrival_turn_rad: float = math.radians(5.0)
    goal_reach_m: float = 0.2  # a frontier the robot cannot stand on is seen from this close
    # A step makes progress when the path cost to the goal falls by min_progress_m or the
    # well-seen area grows by min_gain_m2 (a frontier that recedes before the robot).
    min_progress_m: float = 0.02
    min_gain_m2: float = 0.003
    patience_steps: int = 6  # steps without progress before a goal is blacklisted
    max_arrivals: int = 2  # scans from the goal itself before its frontier is given up
    short_move_share: float = 0.5  # a move that covered less than this share was stopped
    short_moves_limit: int = 2  # stopped moves towards one goal before it is blacklisted
    blacklist_radius_m: float = 0.12  # frontiers with a goal this close to a blacklisted one
    escape_within_m: float = 0.3  # how far to look for free space when the robot is too close
    backoff_m: float = 0.03  # the reverse move when no free space is that close
    bump_backoff_m: float = 0.03  # the reverse move after a forward move stopped short
    # When no goal is left, the blacklist is cleared once the well-seen area grew by this
    # much since it was last cleared.
    retry_gain_m2: float = 0.05
    max_escapes: int = 8  # escapes in a row that find no way out before giving up
    unknown_cost: float | None = None  # None: plan over seen free space only

    @property
    def step_limits(self) -> StepLimits:
        return StepLimits(self.max_step_m, self.min_step_m, self.turn_tolerance_rad)


@dataclass
class GoalTracker:
    """How the pursuit of the current goal is going (the goal drifts as its frontier recedes)."""

    goal_m: tuple[float, float]
    best_cost: float
    stalled_steps: int = 0
    short_moves: int = 0
    arrivals: int = 0
    arrived_at_m: tuple[float, float] | None = None


@dataclass
class StepReport:
    """What the last call saw and chose, for logs and (later) the dashboard."""

    frontiers: list[Frontier] = field(default_factory=list)
    goal_m: tuple[float, float] | None = None
    path: Path | None = None
    escaping: bool = False
    planning_s: float = 0.0  # view, wavefront, frontiers, choice and path
    view_shape: tuple[int, int] = (0, 0)


class FrontierExplorer:
    """The exploration policy's core: from the best pose and the live map to the next moves."""

    def __init__(self, settings: ExplorerSettings | None = None) -> None:
        self.settings = settings if settings is not None else ExplorerSettings()
        self.blacklist: list[tuple[float, float]] = []
        self.done = False
        self.report = StepReport()
        self._tracker: GoalTracker | None = None
        self._last_pose: Pose | None = None
        self._last_move_m = 0.0
        self._escapes = 0
        self._seen_m2 = 0.0
        self._stopped = False
        self._retried_at_m2 = 0.0  # the well-seen area when the blacklist was last cleared
        self._views = IncrementalView()  # the exploration view, updated where the map changed

    def next_actions(self, best_pose: Pose, grid: OccupancyGrid) -> list[Action] | None:
        """The moves to make before the next scan; None when no reachable frontier is left."""
        if self.done:
            return None
        started = time.perf_counter()
        s = self.settings
        self._stopped = False
        self._note_stopped_move(best_pose)
        if self._stopped and s.bump_backoff_m > 0.0:
            # A forward move stopped short ran into a wall the map puts further away (the
            # pose is off by a few centimetres): back away from it before planning again,
            # or the next step, planned from the same pose, runs into it once more.
            self.report = StepReport()
            self._last_pose = best_pose
            self._last_move_m = -s.bump_backoff_m
            return [Move(-s.bump_backoff_m)]
        view = self._views.view(
            grid,
            cell_m=s.view_cell_m,
            max_wall_distance_m=planner_reach_m(s.robot_radius_m + s.margin_m, s.shortcut_margin_m),
        )
        planner = GridPlanner(
            view,
            robot_radius_m=s.robot_radius_m,
            margin_m=s.margin_m,
            unknown_cost=s.unknown_cost,
            shortcut_margin_m=s.shortcut_margin_m,
        )
        self.report = StepReport(view_shape=view.shape)
        wave = planner.wavefront((best_pose.x, best_pose.y))
        if wave is None:
            actions = self._escape(planner, best_pose)
        else:
            self._escapes = 0
            complete = well_seen(view, s.complete_share, min_wall_distance_m=s.robot_radius_m)
            seen_m2 = float(np.count_nonzero(complete.classes == FREE)) * complete.resolution_m**2
            gained = seen_m2 - self._seen_m2 >= s.min_gain_m2
            self._seen_m2 = max(self._seen_m2, seen_m2)
            frontiers = find_frontiers(
                complete,
                robot_diameter_m=2.0 * s.robot_radius_m,
                free_space=wave.reachable,
                goal_reach_m=s.goal_reach_m,
            )
            self.report.frontiers = frontiers
            actions = self._pursue(best_pose, wave, frontiers, gained)
        self.report.planning_s = time.perf_counter() - started
        if actions is None:
            self.done = True
        self._last_pose = best_pose
        self._last_move_m = sum(a.distance_m for a in actions or [] if isinstance(a, Move))
        return actions

    # ------------------------------------------------------------------ choosing a goal

    def _pursue(
        self, pose: Pose, wave: Wavefront, frontiers: list[Frontier], gained: bool
    ) -> list[Action] | None:
        """Choose the best frontier that is not given up on, and take a step towards it."""
        s = self.settings
        while True:
            choice = self._choose(wave, frontiers)
            if (
                choice is None
                and self.blacklist
                and self._seen_m2 >= self._retried_at_m2 + s.retry_gain_m2
            ):
                # Goals given up on may be within reach now that the map has grown (a pose
                # that was off by a few centimetres at the time, a wall seen shorter since):
                # try them all once more before finishing.
                self.blacklist.clear()
                self._retried_at_m2 = self._seen_m2
                continue
            if choice is None:
                return None
            goal, cost = choice
            path = wave.path_to(goal)
            if path is None:  # cannot happen for a reached cell; give it up all the same
                self._give_up(goal)
                continue
            tracker = self._track(goal, cost, gained)
            if tracker is None:
                self._give_up(goal)
                continue
            self.report.goal_m = goal
            self.report.path = path
            if path.length_m < s.arrived_m:
                # On the goal after a scan from there, its frontier should have gone.
                if tracker.arrived_at_m is None or not _near(
                    goal, tracker.arrived_at_m, s.arrived_m
                ):
                    tracker.arrivals = 0
                tracker.arrivals += 1
                tracker.arrived_at_m = goal
                if tracker.arrivals >= s.max_arrivals or s.arrival_turn_rad == 0.0:
                    self._give_up(goal)
                    continue
                return [Rotate(s.arrival_turn_rad)]
            return self._step_along(pose, path)

    def _choose(
        self, wave: Wavefront, frontiers: list[Frontier]
    ) -> tuple[tuple[float, float], float] | None:
        s = self.settings
        best: tuple[float, tuple[float, float], float] | None = None
        for frontier in frontiers:
            goal = frontier.goal_m
            if goal is None or self._blacklisted(goal):
                continue
            cost = wave.cost_to(goal)
            if not math.isfinite(cost):
                continue
            score = s.potential_scale * cost - s.gain_scale * frontier.size_m
            if self._tracker is not None and _near(goal, self._tracker.goal_m, s.goal_tolerance_m):
                score -= s.switch_bonus_m
            if best is None or score < best[0]:
                best = (score, goal, cost)
        return None if best is None else (best[1], best[2])

    def _track(self, goal: tuple[float, float], cost: float, gained: bool) -> GoalTracker | None:
        """Follow the pursuit of ``goal``; None once it stalled or stopped the robot too often."""
        s = self.settings
        tracker = self._tracker
        if tracker is None or not _near(goal, tracker.goal_m, s.goal_tolerance_m):
            self._tracker = GoalTracker(goal, cost)
            return self._tracker
        tracker.goal_m = goal  # the frontier moves as the map fills in: follow it
        if cost < tracker.best_cost - s.min_progress_m or gained:
            tracker.best_cost = min(cost, tracker.best_cost)
            tracker.stalled_steps = 0
        else:
            tracker.stalled_steps += 1
        if tracker.stalled_steps >= s.patience_steps or tracker.short_moves >= s.short_moves_limit:
            return None
        return tracker

    def _note_stopped_move(self, pose: Pose) -> None:
        """A move that ended well short of what was asked hit something (or slipped)."""
        if self._last_pose is None or self._tracker is None or self._last_move_m == 0.0:
            return
        moved_m = math.hypot(pose.x - self._last_pose.x, pose.y - self._last_pose.y)
        if moved_m < self.settings.short_move_share * abs(self._last_move_m):
            self._tracker.short_moves += 1
            self._stopped = self._last_move_m > 0.0

    def _give_up(self, goal: tuple[float, float]) -> None:
        self.blacklist.append(goal)
        self._tracker = None

    def _blacklisted(self, goal: tuple[float, float]) -> bool:
        radius = self.settings.blacklist_radius_m
        return any(_near(goal, b, radius) for b in self.blacklist)

    # ------------------------------------------------------------------ moving

    def _step_along(self, pose: Pose, path: Path) -> list[Action]:
        return step_along(pose, path, self.settings.step_limits)

    def _escape(self, planner: GridPlanner, pose: Pose) -> list[Action] | None:
        """The robot stands where the planner may not: back off (see ``escape_step``), and
        give up after ``max_escapes`` in a row."""
        s = self.settings
        self.report.escaping = True
        self._escapes += 1
        if self._escapes > s.max_escapes:
            return None
        return escape_step(
            planner, pose, s.step_limits, within_m=s.escape_within_m, backoff_m=s.backoff_m
        )


class FrontierPolicy:
    """The Policy protocol over a FrontierExplorer: each step plans on the SLAM view."""

    needs_map = True

    def __init__(self, explorer: FrontierExplorer) -> None:
        self.explorer = explorer

    def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
        if slam is None:
            raise ValueError("frontier exploration plans on the SLAM map: run SLAM beside it")
        return self.explorer.next_actions(slam.best_pose, slam.live_map())


def _near(a: tuple[float, float], b: tuple[float, float], radius_m: float) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= radius_m
