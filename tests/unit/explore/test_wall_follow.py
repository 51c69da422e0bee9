import math
from pathlib import Path

import numpy as np
import pytest

from backend.explore.actions import Move, Rotate
from backend.explore.policy import run_policy
from backend.explore.wall_follow import Phase, WallFollowPolicy
from backend.links.sim_link import open_sim_link
from backend.sim.world import BUNDLED_WORLDS_DIR, World, load_world
from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose

# The narrow maze's 26 cm corridors leave no room for the follower's 15 cm stand-off from
# the wall: it jams there, which is what frontier exploration is for.
WORLDS = sorted(w for w in BUNDLED_WORLDS_DIR.glob("*.yaml") if w.stem != "narrow_maze")
IR = SensorGeometry(kind="ir", beam_angles_rad=TURRET_ANGLES_RAD, max_range_m=0.7)


def observation(ranges_by_bearing_deg: dict[int, float]) -> Observation:
    """A 36-beam scan that sees nothing except the given bearings (degrees, multiples of 10)."""
    ranges = np.full(36, np.nan)
    for bearing_deg, range_m in ranges_by_bearing_deg.items():
        ranges[(bearing_deg // 10) % 36] = range_m
    return Observation(t=0.0, odom=Pose(0.0, 0.0, 0.0), ranges_m=ranges)


def wall_on_the_right(distance_m: float) -> dict[int, float]:
    """Ranges to a straight wall parallel to the heading, ``distance_m`` to the right."""
    return {
        b: distance_m / math.sin(math.radians(-b))
        for b in range(-150, -20, 10)
        if distance_m / math.sin(math.radians(-b)) < 0.7
    }


def test_turns_to_the_nearest_wall_then_approaches_it() -> None:
    policy = WallFollowPolicy(IR)
    actions = policy.decide(observation({90: 0.5, 180: 0.3}), None)
    assert actions == [Rotate(pytest.approx(math.pi))]
    assert policy.phase is Phase.APPROACH
    assert policy.decide(observation({0: 0.3}), None) == [Move(pytest.approx(0.08))]
    assert policy.decide(observation({0: 0.15}), None) == [Rotate(math.pi / 2)]
    assert policy.phase is Phase.FOLLOW


def following(wall_distance_m: float = 0.15) -> WallFollowPolicy:
    policy = WallFollowPolicy(IR, wall_distance_m=wall_distance_m)
    policy.phase = Phase.FOLLOW
    return policy


def test_follows_a_straight_wall_forward_without_turning() -> None:
    actions = following().decide(observation(wall_on_the_right(0.15)), None)
    assert actions == [Move(pytest.approx(0.08))]


def test_turns_left_when_the_front_is_blocked() -> None:
    ranges = wall_on_the_right(0.15) | {0: 0.14, 10: 0.15, -10: 0.15}
    actions = following().decide(observation(ranges), None)
    assert actions is not None and actions[-1] == Rotate(math.pi / 2)


def test_turns_right_into_an_opening_on_the_right() -> None:
    actions = following().decide(observation({0: 0.6}), None)
    assert actions is not None
    rotations = [a.angle_rad for a in actions if isinstance(a, Rotate)]
    assert rotations == [pytest.approx(-math.pi / 2)]
    assert isinstance(actions[-1], Move) and actions[-1].distance_m > 0


def test_steers_back_towards_a_wall_that_is_too_far() -> None:
    actions = following().decide(observation(wall_on_the_right(0.25)), None)
    assert actions is not None and isinstance(actions[0], Rotate)
    assert actions[0].angle_rad < 0  # turn right, towards the wall


def test_stops_at_its_time_limit() -> None:
    policy = WallFollowPolicy(IR, time_limit_s=10.0)
    first = Observation(t=100.0, odom=Pose(0, 0, 0), ranges_m=np.full(36, np.nan))
    late = Observation(t=110.0, odom=Pose(0, 0, 0), ranges_m=np.full(36, np.nan))
    assert policy.decide(first, None) is not None
    assert policy.decide(late, None) is None


def explore(world: World, steps: int, seed: int) -> tuple[np.ndarray, int]:
    link = open_sim_link(world, seed=seed)
    policy = WallFollowPolicy(link.sensor, robot_radius_m=link.robot.radius_m)
    truths: list[Pose] = []
    run_policy(link, policy, steps, on_observation=lambda o: truths.append(o.truth))  # type: ignore[arg-type]
    return np.array([[p.x, p.y] for p in truths]), link.bumps


@pytest.mark.parametrize("world_file", WORLDS, ids=[w.stem for w in WORLDS])
def test_explores_every_bundled_world_without_getting_stuck(world_file: Path) -> None:
    world = load_world(world_file)
    steps = 250
    path, bumps = explore(world, steps, seed=3)
    # Never stuck: in every window of 25 scans the robot gets at least 10 cm from where it was.
    window = 25
    for start in range(0, steps - window):
        spread = np.linalg.norm(path[start : start + window] - path[start], axis=1).max()
        assert spread > 0.10, f"stuck near {path[start]} from scan {start}"
    # It explores: the path visits many distinct 10 cm cells and rarely touches a wall.
    cells = {(int(x // 0.1), int(y // 0.1)) for x, y in path}
    assert len(cells) >= 40
    assert bumps <= steps // 20
    assert not world.is_wall(path[:, 0], path[:, 1]).any()
