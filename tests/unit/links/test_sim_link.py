import math

import numpy as np
import pytest

from backend.links.sim_link import SimLink, open_sim_link
from backend.sim.ev3 import DriveNoise, VirtualEV3
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world
from backend.slam.pose import Pose

ARENA = load_world(BUNDLED_WORLDS_DIR / "arena.yaml")


def exact_link() -> SimLink:
    return SimLink(VirtualEV3(ARENA, noise=DriveNoise.none(), seed=0))


def test_odometry_starts_at_the_origin_and_truth_at_the_world_start() -> None:
    observation = exact_link().scan()
    assert observation.odom == Pose(0.0, 0.0, 0.0)
    assert observation.truth == pytest.approx(ARENA.start)
    assert observation.ranges_m.shape == (36,)


def test_odometry_follows_the_encoders_without_noise() -> None:
    link = exact_link()
    link.move(0.2)
    link.rotate(math.pi / 2)
    link.move(0.1)
    odom = link.scan().odom
    # Encoders count whole degrees, so odometry is exact only to a fraction of a millimetre.
    assert odom.x == pytest.approx(0.2, abs=1e-3)
    assert odom.y == pytest.approx(0.1, abs=1e-3)
    assert odom.theta == pytest.approx(math.pi / 2, abs=0.02)


def test_with_slip_odometry_and_truth_part_ways() -> None:
    link = open_sim_link(ARENA, seed=4)
    start = link.scan().truth
    assert start is not None
    for _ in range(4):
        link.move(0.2)
        link.rotate(math.pi / 2)
    end = link.scan()
    assert end.truth is not None
    true_travel = math.hypot(end.truth.x - start.x, end.truth.y - start.y)
    odom_travel = math.hypot(end.odom.x, end.odom.y)
    assert abs(true_travel - odom_travel) > 1e-4 or abs(end.odom.theta) > 1e-4


def test_counts_moves_that_end_at_a_wall() -> None:
    link = exact_link()
    link.move(5.0)  # far more than the arena is wide
    assert link.bumps == 1
    ranges = link.scan().ranges_m
    assert np.nanmin(ranges) < 0.1
