"""Go to a point the user picked on the map: plan on the live SLAM map, one step per scan.

Every call plans afresh, as the explorer does: the live map coarsened to the
exploration view (``grid_view``), a wavefront from the best pose on the
inflated grid (``path_planning``), then one step along the path
(``path_following``). Replanning after every scan lets the path bend around
walls that the last scan revealed, and lets a goal turn out unreachable.

A goal must lie on free space that the map has seen; one on free space too
close to a wall for the robot's disc is taken to the nearest point the robot
fits on, if that is close. The goal is reached when the best pose is within
``arrived_m`` of it; it is unreachable when the goal lies in a wall or in
unseen space, when no path over seen free space leads there, or when the
robot stops making progress (something the map does not show is in the way).

Poses and goals are in the SLAM map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from backend.explore.actions import Action
from backend.explore.frontier_explorer import ExplorerSettings
from backend.explore.grid_view import OCCUPIED, UNKNOWN
from backend.explore.path_following import StepLimits, escape_step, step_along
from backend.explore.path_planning import GridPlanner, Path
from backend.explore.view_updates import IncrementalView, planner_reach_m
from backend.slam.grid_map import OccupancyGrid
from backend.slam.pose import Pose


class GoalStatus(StrEnum):
    """Where a goal stands; the API, the frames and stats.json carry these strings."""

    DRIVING = "driving"
    ARRIVED = "arrived"
    UNREACHABLE = "unreachable"
    CANCELLED = "cancelled"


@dataclass(frozen=True)
class GoToSettings:
    """Planning as the explorer plans (the same view and inflation), and when to stop."""

    robot_radius_m: float = ExplorerSettings.robot_radius_m
    margin_m: float = ExplorerSettings.margin_m
    view_cell_m: float = ExplorerSettings.view_cell_m
    limits: StepLimits = field(default_factory=StepLimits)
    arrived_m: float = 0.05  # closer than this, the robot stands on its goal
    # A goal on free space too close to a wall for the robot is moved to the nearest point
    # the robot fits on, if there is one this close.
    fit_within_m: float = 0.1
    # A step makes progress when the path to the goal gets this much shorter; after
    # patience_steps steps without, something the map does not show is in the way.
    min_progress_m: float = 0.02
    patience_steps: int = 8
    escape_within_m: float = ExplorerSettings.escape_within_m
    backoff_m: float = ExplorerSettings.backoff_m


class GoTo:
    """The drive to one goal: call :meth:`next_actions` after every scan until it is over."""

    def __init__(self, goal_m: tuple[float, float], settings: GoToSettings | None = None) -> None:
        self.goal_m = (float(goal_m[0]), float(goal_m[1]))
        self.settings = settings if settings is not None else GoToSettings()
        self.detail: str | None = None  # why it is unreachable or was cancelled
        self.path: Path | None = None  # the last path planned, from the robot to the goal
        self._status = GoalStatus.DRIVING
        self._cancelled = False
        self._best_remaining_m = math.inf
        self._stalled_steps = 0
        self._views = IncrementalView()  # the exploration view, updated where the map changed

    @property
    def status(self) -> GoalStatus:
        # A cancel may come from another thread while a step plans: it wins.
        return GoalStatus.CANCELLED if self._cancelled else self._status

    @property
    def driving(self) -> bool:
        return self.status is GoalStatus.DRIVING

    def cancel(self, detail: str) -> None:
        """Stop driving to this goal (a new goal, a teleop command, the run's end)."""
        if self.driving:
            self.detail = detail
            self._cancelled = True

    def problem(self, best_pose: Pose, grid: OccupancyGrid) -> str | None:
        """Why the goal cannot be driven to on this map, or None: to refuse a goal at once."""
        planner = self._planner(grid)
        target, problem = self._target(planner)
        if problem is not None or target is None:
            return problem
        wave = planner.wavefront((best_pose.x, best_pose.y))
        if wave is not None and wave.path_to(target) is None:
            return self._no_path()
        return None  # a robot that must first back off from a wall is judged after it has

    def next_actions(self, best_pose: Pose, grid: OccupancyGrid) -> list[Action]:
        """The moves to make before the next scan; none once the goal is reached or found
        unreachable (``status`` and ``detail`` say which)."""
        if not self.driving:
            return []
        s = self.settings
        if _distance_m(best_pose, self.goal_m) <= s.arrived_m:
            return self._end(GoalStatus.ARRIVED)
        planner = self._planner(grid)
        target, problem = self._target(planner)
        if problem is not None or target is None:
            return self._end(GoalStatus.UNREACHABLE, problem)
        if _distance_m(best_pose, target) <= s.arrived_m:
            return self._end(GoalStatus.ARRIVED)
        wave = planner.wavefront((best_pose.x, best_pose.y))
        if wave is None:  # too close to a wall to plan from: back off first
            self.path = None
            return self._unless_stalled(
                escape_step(
                    planner,
                    best_pose,
                    s.limits,
                    within_m=s.escape_within_m,
                    backoff_m=s.backoff_m,
                ),
                progressed=False,
            )
        path = wave.path_to(target)
        if path is None:
            return self._end(GoalStatus.UNREACHABLE, self._no_path())
        path = _ending_at(path, target)
        self.path = path
        progressed = path.length_m < self._best_remaining_m - s.min_progress_m
        self._best_remaining_m = min(self._best_remaining_m, path.length_m)
        return self._unless_stalled(step_along(best_pose, path, s.limits), progressed=progressed)

    def report(self) -> dict[str, Any]:
        """The goal as the API and the frames show it (``stats.goal``)."""
        return {
            "x": self.goal_m[0],
            "y": self.goal_m[1],
            "status": str(self.status),
            "detail": self.detail,
            "remaining_m": self.path.length_m if self.path is not None and self.driving else None,
        }

    # ------------------------------------------------------------------ planning

    def _planner(self, grid: OccupancyGrid) -> GridPlanner:
        s = self.settings
        view = self._views.view(
            grid,
            cell_m=s.view_cell_m,
            max_wall_distance_m=planner_reach_m(s.robot_radius_m + s.margin_m),
        )
        return GridPlanner(view, robot_radius_m=s.robot_radius_m, margin_m=s.margin_m)

    def _target(self, planner: GridPlanner) -> tuple[tuple[float, float] | None, str | None]:
        """The point to drive to (the goal, or the nearest point the robot fits on), or why
        there is none."""
        grid = planner.grid
        row, col = grid.cell_of(*self.goal_m)
        if not grid.contains(row, col):
            return None, "the goal is outside the map; pick a point on the mapped free space"
        cell = int(grid.classes[row, col])
        if cell == OCCUPIED:
            return None, "the goal is in a wall; pick a point on the mapped free space"
        if cell == UNKNOWN:
            return None, (
                "the goal is in space the map has not seen yet; pick a point on the mapped "
                "free space"
            )
        if planner.is_traversable(row, col):
            return self.goal_m, None
        nearest = planner.nearest_traversable_m(self.goal_m, self.settings.fit_within_m)
        if nearest is None:
            radius_cm = round(100 * self.settings.robot_radius_m)
            return None, (
                f"the goal is too close to a wall for the robot (a {radius_cm} cm radius); "
                "pick a point further from the walls"
            )
        return nearest, None

    def _no_path(self) -> str:
        return "no path leads to the goal over the mapped free space"

    def _unless_stalled(self, actions: list[Action], *, progressed: bool) -> list[Action]:
        self._stalled_steps = 0 if progressed else self._stalled_steps + 1
        if self._stalled_steps >= self.settings.patience_steps:
            return self._end(
                GoalStatus.UNREACHABLE,
                f"the robot made no progress towards the goal in {self._stalled_steps} scans; "
                "something may be in the way",
            )
        return actions

    def _end(self, status: GoalStatus, detail: str | None = None) -> list[Action]:
        if not self._cancelled:
            self._status = status
            self.detail = detail
        self.path = None
        return []


def _ending_at(path: Path, target_m: tuple[float, float]) -> Path:
    """The path with its last corner on the target itself rather than on its cell's centre
    (a view cell is 4 cm: the centre may lie 3 cm from the goal)."""
    waypoints = path.waypoints_m.copy()
    end = np.array(target_m, dtype=np.float64)
    if len(waypoints) >= 2:
        waypoints[-1] = end
    else:
        waypoints = np.vstack([waypoints, end])
    length_m = float(np.hypot(*np.diff(waypoints, axis=0).T).sum())
    return Path(waypoints, length_m, path.cost)


def _distance_m(pose: Pose, point_m: tuple[float, float]) -> float:
    return math.hypot(point_m[0] - pose.x, point_m[1] - pose.y)
