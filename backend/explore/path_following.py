"""Following a planned path one scan at a time: face the next corner, drive at most one step.

The frontier explorer and go-to both replan after every scan, so each needs only the first
stretch of its path: turn towards the first corner that is worth a move and drive at most
``max_step_m`` towards it. Short steps keep the map fresh under the wheels (the next scan
may show that the path crosses a wall) and keep an odometry error from growing unchecked
between two corrections by the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from backend.explore.actions import Action, Move, Rotate
from backend.explore.path_planning import GridPlanner, Path
from backend.slam.pose import Pose, wrap_angle


@dataclass(frozen=True)
class StepLimits:
    """How far one step goes and what is too small to be worth a command."""

    max_step_m: float = 0.2  # longest move between two scans
    min_step_m: float = 0.01  # shorter moves are not worth a command
    turn_tolerance_rad: float = math.radians(3.0)  # smaller heading errors are not turned away


def step_along(pose: Pose, path: Path, limits: StepLimits) -> list[Action]:
    """Face the first corner of the path that is worth a move, and drive towards it."""
    target = path.waypoints_m[-1]
    for waypoint in path.waypoints_m[1:]:
        if math.hypot(waypoint[0] - pose.x, waypoint[1] - pose.y) >= limits.min_step_m:
            target = waypoint
            break
    return drive_to(pose, (float(target[0]), float(target[1])), limits, reverse_ok=False)


def drive_to(
    pose: Pose, target_m: tuple[float, float], limits: StepLimits, *, reverse_ok: bool
) -> list[Action]:
    """Turn towards a point and drive at most one step to it; with ``reverse_ok`` a point
    behind the robot is backed towards instead of turned to."""
    dx, dy = target_m[0] - pose.x, target_m[1] - pose.y
    distance_m = math.hypot(dx, dy)
    bearing = wrap_angle(math.atan2(dy, dx) - pose.theta)
    direction = 1.0
    if reverse_ok and abs(bearing) > math.pi / 2:
        bearing = wrap_angle(bearing + math.pi)
        direction = -1.0
    actions: list[Action] = []
    if abs(bearing) > limits.turn_tolerance_rad:
        actions.append(Rotate(bearing))
    step_m = min(limits.max_step_m, distance_m)
    if step_m >= limits.min_step_m:
        actions.append(Move(direction * step_m))
    return actions


def escape_step(
    planner: GridPlanner, pose: Pose, limits: StepLimits, *, within_m: float, backoff_m: float
) -> list[Action]:
    """The robot stands where the planner may not (too close to a wall, or on a cell it has
    not seen free): back off to the nearest free cell, in reverse if it lies behind, or
    reverse ``backoff_m`` when none is ``within_m``."""
    target = planner.nearest_traversable_m((pose.x, pose.y), within_m)
    if target is None:
        return [Move(-backoff_m)]
    return drive_to(pose, target, limits, reverse_ok=True)
