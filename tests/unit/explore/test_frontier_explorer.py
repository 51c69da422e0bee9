import math

import numpy as np
import pytest
from scipy import ndimage

from backend.explore.actions import Action, Move, Rotate
from backend.explore.frontier_explorer import ExplorerSettings, FrontierExplorer, FrontierPolicy
from backend.explore.grid_view import FREE, OCCUPIED, UNKNOWN
from backend.explore.policy import run_policy
from backend.explore.slam_view import SlamView
from backend.links.sim_link import open_sim_link
from backend.sim.world import BUNDLED_WORLDS_DIR, World, load_world
from backend.slam.engine import SlamEngine
from backend.slam.grid_map import OccupancyGrid
from backend.slam.observation import Observation
from backend.slam.pose import Pose, relative
from backend.slam.settings import SlamSettings
from tests.support.maps import occupancy, room

STILL = Observation(t=0.0, odom=Pose(0.0, 0.0, 0.0), ranges_m=np.full(36, np.nan))


def half_known_room() -> np.ndarray:
    """The left half of a 1.2 x 0.8 m room is mapped; the right half is unknown."""
    classes = room()
    classes[:, 60:] = UNKNOWN
    return classes


def assert_small_turn_then_full_step(actions: object) -> None:
    """Facing the frontier nearly straight on: at most a small correction, then one full step."""
    assert isinstance(actions, list) and isinstance(actions[-1], Move)
    assert actions[-1].distance_m == pytest.approx(0.2)
    assert all(isinstance(a, Rotate) and abs(a.angle_rad) < 0.1 for a in actions[:-1])


def test_drives_towards_the_frontier_in_steps_of_at_most_max_step() -> None:
    explorer = FrontierExplorer(ExplorerSettings(max_step_m=0.2))
    actions = explorer.next_actions(Pose(0.3, 0.4, 0.0), occupancy(half_known_room()))
    assert_small_turn_then_full_step(actions)
    goal = explorer.report.goal_m
    assert goal is not None and 0.55 <= goal[0] <= 0.6 and abs(goal[1] - 0.4) <= 0.05


def test_turns_to_face_the_path_first() -> None:
    explorer = FrontierExplorer()
    actions = explorer.next_actions(Pose(0.3, 0.4, math.pi / 2), occupancy(half_known_room()))
    assert actions is not None and len(actions) == 2
    turn, move = actions
    assert isinstance(turn, Rotate) and turn.angle_rad == pytest.approx(-math.pi / 2, abs=0.15)
    assert isinstance(move, Move) and 0.0 < move.distance_m <= 0.2


def test_is_done_when_the_room_is_mapped() -> None:
    explorer = FrontierExplorer()
    grid = occupancy(room())
    assert explorer.next_actions(Pose(0.6, 0.4, 0.0), grid) is None
    assert explorer.done
    assert explorer.next_actions(Pose(0.6, 0.4, 0.0), occupancy(half_known_room())) is None


def test_is_done_when_the_only_frontier_is_behind_a_gap_too_narrow_for_the_robot() -> None:
    classes = room()
    classes[:, 60:63] = OCCUPIED  # a dividing wall...
    classes[35:45, 60:63] = FREE  # ...with a 10 cm gap, too narrow for a 14 cm robot
    classes[:, 90:] = UNKNOWN  # the far side is partly mapped: a long frontier at x = 0.9 m
    classes[:, -1] = UNKNOWN
    assert FrontierExplorer().next_actions(Pose(0.3, 0.4, 0.0), occupancy(classes)) is None
    classes[25:55, 60:63] = FREE  # a 30 cm doorway: now it is worth going
    assert FrontierExplorer().next_actions(Pose(0.3, 0.4, 0.0), occupancy(classes)) is not None


def test_backs_off_from_a_wall_that_is_too_close() -> None:
    explorer = FrontierExplorer()
    # 5 cm from the left wall's face, facing it: reverse away, without turning round.
    actions = explorer.next_actions(Pose(0.06, 0.4, math.pi), occupancy(half_known_room()))
    assert actions is not None and explorer.report.escaping
    moves = [a.distance_m for a in actions if isinstance(a, Move)]
    turns = [a.angle_rad for a in actions if isinstance(a, Rotate)]
    assert len(moves) == 1 and -0.2 <= moves[0] < 0.0
    assert all(abs(t) < math.pi / 4 for t in turns)


def test_gives_up_a_goal_the_robot_does_not_get_closer_to() -> None:
    # The robot never moves (as if it bumped each time): the frontier is blacklisted, and
    # with no other frontier left exploration ends instead of pushing on forever.
    settings = ExplorerSettings()
    explorer = FrontierExplorer(settings)
    grid = occupancy(half_known_room())
    pose = Pose(0.3, 0.4, 0.0)
    calls = 0
    while explorer.next_actions(pose, grid) is not None:
        calls += 1
        assert calls <= settings.patience_steps + 2
    assert calls >= settings.short_moves_limit
    assert len(explorer.blacklist) == 1


def test_the_policy_plans_on_the_slam_view_and_builds_the_map_once() -> None:
    grid = occupancy(half_known_room())
    built: list[int] = []

    def live_map() -> OccupancyGrid:
        built.append(1)
        return grid

    policy = FrontierPolicy(FrontierExplorer())
    slam = SlamView(Pose(0.3, 0.4, 0.0), np.zeros((3, 3)), live_map)
    assert policy.needs_map
    assert_small_turn_then_full_step(policy.decide(STILL, slam))
    assert built == [1]


def test_the_policy_needs_slam_beside_it() -> None:
    policy = FrontierPolicy(FrontierExplorer())
    with pytest.raises(ValueError, match="SLAM"):
        policy.decide(STILL, None)
    link = open_sim_link(load_world(BUNDLED_WORLDS_DIR / "arena.yaml"))
    with pytest.raises(ValueError, match="SLAM engine"):
        run_policy(link, policy, 5)


# --- closed loop: the simulated EV3, the SLAM engine and the explorer -----------------------


def reachable_floor(world: World, radius_m: float) -> np.ndarray:
    """World cells (rows-down) at least ``radius_m`` from a wall and connected to the start."""
    walls = np.pad(world.occupied, 1, constant_values=True)
    distance_m = ndimage.distance_transform_edt(~walls)[1:-1, 1:-1] * world.resolution_m
    open_floor = distance_m - 0.5 * world.resolution_m >= radius_m  # to the wall cell's edge
    labels, _ = ndimage.label(open_floor)
    row, col = world.cell_of(world.start.x, world.start.y)
    return labels == labels[int(row), int(col)]


def known_share(world: World, grid: OccupancyGrid, first_truth: Pose, radius_m: float) -> float:
    """Share of the reachable floor that the map classes as known, placed in the map frame
    (whose origin is the robot's first pose)."""
    rows, cols = np.nonzero(reachable_floor(world, radius_m))
    x, y = world.center_of(rows, cols)
    cos_t, sin_t = math.cos(first_truth.theta), math.sin(first_truth.theta)
    dx, dy = x - first_truth.x, y - first_truth.y
    map_x, map_y = cos_t * dx + sin_t * dy, -sin_t * dx + cos_t * dy
    classes = grid.classes()
    map_col = np.floor((map_x - grid.origin_xy_m[0]) / grid.resolution_m).astype(np.int64)
    map_row_up = np.floor((map_y - grid.origin_xy_m[1]) / grid.resolution_m).astype(np.int64)
    map_row = classes.shape[0] - 1 - map_row_up
    inside = (map_row >= 0) & (map_row < classes.shape[0])
    inside &= (map_col >= 0) & (map_col < classes.shape[1])
    known = np.zeros(rows.size, dtype=bool)
    known[inside] = classes[map_row[inside], map_col[inside]] != UNKNOWN
    return float(known.mean())


@pytest.mark.parametrize(
    ("world_name", "seed", "max_scans"),
    [("arena", 0, 120), ("arena", 1, 120), ("labyrinth", 0, 400)],
)
def test_explores_a_bundled_world_to_the_end_by_itself(
    world_name: str, seed: int, max_scans: int
) -> None:
    world = load_world(BUNDLED_WORLDS_DIR / f"{world_name}.yaml")
    link = open_sim_link(world, seed=seed)
    engine = SlamEngine(link.sensor, SlamSettings.for_sensor(link.sensor))
    explorer = FrontierExplorer(ExplorerSettings(robot_radius_m=link.robot.radius_m))
    frontier_policy = FrontierPolicy(explorer)
    planned: list[Pose] = []  # the SLAM pose of every step, as the policy saw it
    truths: list[Pose] = []

    class Watched:
        needs_map = True

        def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
            assert slam is not None
            planned.append(slam.best_pose)
            return frontier_policy.decide(observation, slam)

    def take(observation: Observation) -> None:
        assert observation.truth is not None
        truths.append(observation.truth)

    scans = run_policy(link, Watched(), max_scans, on_observation=take, engine=engine)

    assert explorer.done and scans < max_scans  # it stopped by itself
    share = known_share(world, engine.best_map(rebuild=False), truths[0], link.robot.radius_m)
    assert share >= 0.95
    assert link.bumps <= 2
    path = np.array([[p.x, p.y] for p in truths])
    assert not world.is_wall(path[:, 0], path[:, 1]).any()
    # The SLAM pose it planned with stayed close to the truth (in the map frame).
    errors = [
        math.dist((p.x, p.y), relative(truths[0], t)[:2])
        for p, t in zip(planned, truths, strict=True)
    ]
    assert float(np.mean(errors)) < 0.1
