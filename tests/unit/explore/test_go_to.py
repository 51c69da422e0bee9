import math

import numpy as np
import pytest
from scipy import ndimage

from backend.explore.actions import Action, Move, Rotate
from backend.explore.go_to import GoalStatus, GoTo
from backend.explore.grid_view import OCCUPIED, UNKNOWN
from backend.slam.grid_map import OccupancyGrid
from backend.slam.pose import Pose
from tests.support.maps import RES, occupancy, room

RADIUS_M = 0.07


def room_with_a_wall() -> np.ndarray:
    """A 1.2 x 0.8 m room split at x = 0.6 m by a wall from the floor up to y = 0.5 m."""
    classes = room()
    classes[-50:, 59:62] = OCCUPIED
    return classes


def apply(pose: Pose, actions: list[Action]) -> tuple[Pose, list[tuple[float, float]]]:
    """A robot that does exactly what it is told; the points it passes, a centimetre apart."""
    passed = []
    for action in actions:
        if isinstance(action, Rotate):
            pose = Pose(pose.x, pose.y, pose.theta + action.angle_rad)
        else:
            assert isinstance(action, Move)
            steps = max(1, math.ceil(abs(action.distance_m) / 0.01))
            for _ in range(steps):
                d = action.distance_m / steps
                pose = Pose(
                    pose.x + d * math.cos(pose.theta), pose.y + d * math.sin(pose.theta), pose.theta
                )
                passed.append((pose.x, pose.y))
    return pose, passed


def drive(goal: GoTo, pose: Pose, grid: OccupancyGrid, max_steps: int = 40):  # type: ignore[no-untyped-def]
    passed: list[tuple[float, float]] = []
    for step in range(max_steps):
        actions = goal.next_actions(pose, grid)
        if not goal.driving:
            return pose, passed, step
        assert all(abs(a.distance_m) <= 0.2 + 1e-9 for a in actions if isinstance(a, Move))
        pose, more = apply(pose, actions)
        passed += more
    raise AssertionError(f"still driving after {max_steps} steps, at {pose}")


def wall_distance_m(classes: np.ndarray, points: list[tuple[float, float]]) -> float:
    """The smallest distance from the points to the centre of an occupied cell."""
    distance = ndimage.distance_transform_edt(classes != OCCUPIED) * RES
    rows = [classes.shape[0] - 1 - math.floor(y / RES) for _, y in points]
    cols = [math.floor(x / RES) for x, _ in points]
    return float(distance[rows, cols].min())


def test_drives_around_a_wall_to_the_goal_in_steps_and_arrives() -> None:
    classes = room_with_a_wall()
    grid = occupancy(classes)
    goal = GoTo((0.9, 0.25))
    pose, passed, steps = drive(goal, Pose(0.3, 0.25, 0.0), grid)
    assert goal.status is GoalStatus.ARRIVED and goal.detail is None
    assert math.hypot(pose.x - 0.9, pose.y - 0.25) <= 0.05
    assert max(y for _, y in passed) > 0.5 + RADIUS_M  # over the top of the wall
    assert wall_distance_m(classes, passed) >= RADIUS_M
    assert steps >= 5  # one step is at most 20 cm, and the way round is over a metre
    assert goal.next_actions(pose, grid) == []  # arrived: nothing more to do


def test_the_path_ends_on_the_goal_itself_and_starts_at_the_robot() -> None:
    goal = GoTo((0.9, 0.25))
    actions = goal.next_actions(Pose(0.3, 0.25, 0.0), occupancy(room_with_a_wall()))
    assert actions and isinstance(actions[-1], Move)
    assert goal.path is not None and len(goal.path.waypoints_m) >= 3
    np.testing.assert_allclose(goal.path.waypoints_m[0], [0.3, 0.25])
    np.testing.assert_allclose(goal.path.waypoints_m[-1], [0.9, 0.25])
    report = goal.report()
    assert report["status"] == "driving" and report["x"] == 0.9 and report["y"] == 0.25
    assert report["remaining_m"] == pytest.approx(goal.path.length_m)


def test_a_goal_in_reach_is_one_turn_and_one_move() -> None:
    goal = GoTo((0.45, 0.4))
    actions = goal.next_actions(Pose(0.3, 0.4, math.pi / 2), occupancy(room()))
    assert len(actions) == 2
    turn, move = actions
    assert isinstance(turn, Rotate) and turn.angle_rad == pytest.approx(-math.pi / 2, abs=1e-6)
    assert isinstance(move, Move) and move.distance_m == pytest.approx(0.15, abs=1e-6)


@pytest.mark.parametrize(
    ("goal_m", "problem"),
    [
        ((0.6, 0.1), "in a wall"),
        ((0.9, 0.4), "not seen yet"),
        ((2.0, 0.4), "outside the map"),
        ((0.6, 0.02), "in a wall"),  # the room's edge: a wall cell
    ],
)
def test_a_goal_in_a_wall_or_unseen_space_is_unreachable(
    goal_m: tuple[float, float], problem: str
) -> None:
    classes = room_with_a_wall()
    classes[:, 80:] = UNKNOWN
    grid = occupancy(classes)
    pose = Pose(0.3, 0.25, 0.0)
    goal = GoTo(goal_m)
    assert problem in (goal.problem(pose, grid) or "")
    assert goal.next_actions(pose, grid) == []
    assert goal.status is GoalStatus.UNREACHABLE and problem in (goal.detail or "")
    assert goal.report()["status"] == "unreachable"


def test_a_goal_behind_a_closed_wall_has_no_path() -> None:
    classes = room_with_a_wall()
    classes[:, 59:62] = OCCUPIED  # the wall now reaches the ceiling
    grid = occupancy(classes)
    goal = GoTo((0.9, 0.25))
    assert "no path" in (goal.problem(Pose(0.3, 0.25, 0.0), grid) or "")
    assert goal.next_actions(Pose(0.3, 0.25, 0.0), grid) == []
    assert goal.status is GoalStatus.UNREACHABLE


def test_a_goal_on_free_space_too_close_to_a_wall_is_taken_to_where_the_robot_fits() -> None:
    grid = occupancy(room())
    goal = GoTo((0.6, 0.04))  # free, but 3 cm from the wall below: the robot is 7 cm wide
    assert goal.problem(Pose(0.6, 0.4, 0.0), grid) is None
    pose, _, _ = drive(goal, Pose(0.6, 0.4, 0.0), grid)
    assert goal.status is GoalStatus.ARRIVED
    assert abs(pose.x - 0.6) <= 0.05 and 0.04 < pose.y <= 0.04 + 0.1


def test_a_robot_that_does_not_move_gives_up() -> None:
    grid = occupancy(room())
    goal = GoTo((1.0, 0.4))
    pose = Pose(0.2, 0.4, 0.0)
    for _ in range(goal.settings.patience_steps + 1):
        goal.next_actions(pose, grid)  # never applied: something blocks the wheels
    assert goal.status is GoalStatus.UNREACHABLE and "no progress" in (goal.detail or "")


def test_a_cancelled_goal_drives_no_more() -> None:
    grid = occupancy(room())
    goal = GoTo((1.0, 0.4))
    assert goal.next_actions(Pose(0.2, 0.4, 0.0), grid)
    goal.cancel("a new goal")
    assert goal.status is GoalStatus.CANCELLED and goal.detail == "a new goal"
    assert goal.next_actions(Pose(0.2, 0.4, 0.0), grid) == []
    assert goal.report()["remaining_m"] is None


def test_an_arrived_goal_is_not_cancelled_afterwards() -> None:
    goal = GoTo((0.3, 0.4))
    goal.next_actions(Pose(0.31, 0.4, 0.0), occupancy(room()))
    goal.cancel("a teleop command")
    assert goal.status is GoalStatus.ARRIVED and goal.detail is None


def test_a_robot_against_a_wall_backs_off_before_it_plans() -> None:
    grid = occupancy(room())
    goal = GoTo((0.6, 0.4))
    actions = goal.next_actions(Pose(0.6, 0.74, math.pi / 2), grid)  # 5 cm from the ceiling
    assert goal.driving and goal.path is None
    assert any(isinstance(a, Move) and a.distance_m < 0 for a in actions)  # in reverse
