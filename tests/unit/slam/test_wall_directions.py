"""Walls at right angles: straight walls found in a scan, and the heading weight they give."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from backend.slam.engine import SlamEngine
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose
from backend.slam.settings import SlamSettings
from backend.slam.wall_directions import WallDirections, WallSegments, wall_segments

from .conftest import Room


def folded_deg(angle_rad: np.ndarray) -> np.ndarray:
    """An angle's distance from the nearest multiple of 90 degrees, in degrees."""
    quarter = np.mod(np.degrees(angle_rad), 90.0)
    return np.minimum(quarter, 90.0 - quarter)


def test_the_walls_of_a_room_come_out_square_to_the_robots_heading(
    room: Room, ir_sensor: SensorGeometry
) -> None:
    angles = np.asarray(ir_sensor.beam_angles_rad)
    for pose in (Pose(0.3, 0.2, math.radians(20)), Pose(1.2, 0.9, math.radians(-35))):
        walls = wall_segments(room.cast(pose, angles, ir_sensor.max_range_m), ir_sensor)
        assert len(walls) >= 1
        # Turned by the robot's heading, every wall of the room is at 0 or 90 degrees.
        off = folded_deg(walls.angle_rad + pose.theta)
        assert np.all(off < 3 * np.degrees(walls.angle_sd_rad) + 0.5), (off, walls)
        assert np.all(walls.angle_sd_rad < math.radians(5))


def test_a_corner_splits_into_two_walls_and_a_gap_breaks_a_run() -> None:
    sensor = SensorGeometry("ir", tuple(np.radians(np.arange(0, 360, 10.0))), max_range_m=2.0)
    # In a corner 0.4 m ahead and 0.4 m to the left: beams 0..90 degrees see the two walls.
    ranges = np.full(36, np.nan)
    for i in range(10):
        a = math.radians(10 * i)
        ranges[i] = min(0.4 / max(math.cos(a), 1e-9), 0.4 / max(math.sin(a), 1e-9))
    walls = wall_segments(ranges, sensor)
    assert len(walls) == 2
    assert sorted(np.round(np.degrees(walls.angle_rad)) % 180) == [0, 90]
    # The same front wall with its middle beam missing: no wall across the gap, and the
    # two halves are too short to count.
    ranges[[1, 2, 3]] = np.nan
    assert len(wall_segments(ranges, sensor)) == 1  # only the side wall is left


def test_no_returns_or_scattered_points_give_no_walls(ir_sensor: SensorGeometry) -> None:
    assert len(wall_segments(np.full(36, np.nan), ir_sensor)) == 0
    scattered = np.where(np.arange(36) % 2 == 0, 0.5, np.nan)  # every other beam
    assert len(wall_segments(scattered, ir_sensor)) == 0


def walls_at(*degrees: float, sd_deg: float = 1.0) -> WallSegments:
    angles = np.radians(np.array(degrees))
    return WallSegments(np.mod(angles, math.pi), np.full(len(degrees), math.radians(sd_deg)))


def test_headings_square_to_the_map_direction_weigh_most() -> None:
    directions = WallDirections(particles=5, outlier_share=0.1)
    start = np.zeros(5)
    directions.add(start, walls_at(0.0, 90.0))  # the first scan: walls along x and y
    assert np.allclose(directions.dominant_rad(), 0.0)
    # The same two walls seen from five headings: 0, 1, 3, 45 and 90 degrees.
    headings = np.radians([0.0, 1.0, 3.0, 45.0, 90.0])
    seen = walls_at(0.0, 90.0)
    weight = directions.log_likelihood(headings, seen)
    assert weight[0] == 0.0
    assert math.isclose(weight[4], 0.0, abs_tol=1e-9)  # a quarter turn fits as well
    assert weight[0] > weight[1] > weight[2] > weight[3]
    # A wall at an odd angle costs at most the outlier share, per wall.
    assert weight[3] >= 2 * math.log(0.1) - 1e-9
    assert weight[3] < 2 * math.log(0.1) + 0.01


def test_a_particle_without_a_direction_is_not_weighed_and_reorder_follows_parents() -> None:
    directions = WallDirections(particles=3)
    seen = walls_at(10.0)
    assert np.all(directions.log_likelihood(np.zeros(3), seen) == 0.0)
    directions.add(np.radians([0.0, 20.0, 40.0]), seen)
    dominant = np.degrees(directions.dominant_rad())
    assert np.allclose(dominant, [10.0, 30.0, -40.0])  # 50 degrees is -40 off the other axis
    directions.reorder(np.array([2, 2, 0]))
    assert np.allclose(np.degrees(directions.dominant_rad()), [-40.0, -40.0, 10.0])


def test_an_odd_wall_does_not_turn_the_map_direction() -> None:
    directions = WallDirections(particles=1, outlier_share=0.1)
    heading = np.zeros(1)
    for _ in range(5):
        directions.add(heading, walls_at(0.0, 90.0))
    directions.add(heading, walls_at(30.0, 30.0, 30.0))  # a diagonal board, seen three times
    assert abs(math.degrees(directions.dominant_rad()[0])) < 0.1


def test_a_map_whose_walls_are_not_square_switches_the_prior_off() -> None:
    heading = np.zeros(2)
    slanted = WallDirections(particles=2)
    fan = walls_at(0.0, 18.0, 36.0, 54.0, 72.0)  # walls at every angle
    for _ in range(10):
        slanted.add(heading, fan)
    assert slanted.confidence() == 0.0
    assert np.all(slanted.log_likelihood(np.radians([0.0, 20.0]), fan) == 0.0)
    square = WallDirections(particles=2)
    for _ in range(10):
        square.add(heading, walls_at(33.0, 0.0, 90.0))  # one odd wall in three, even first
    assert square.confidence() == 1.0
    assert np.all(square.log_likelihood(np.radians([0.0, 20.0]), walls_at(0.0)) < [1e-9, -1.0])


def heading_errors_deg(engine: SlamEngine, run: list[Observation]) -> np.ndarray:
    errors = []
    for observation in run:
        estimate = engine.update(observation)
        assert observation.truth is not None
        error = estimate.best_pose.theta - observation.truth.theta
        errors.append(math.degrees(math.remainder(error, 2 * math.pi)))
    return np.abs(np.array(errors))


def test_right_angled_walls_hold_the_heading_through_many_turns(
    run_factory: Callable[..., list[Observation]], ir_sensor: SensorGeometry
) -> None:
    """Two laps of the room with 5 % turn noise: with the walls' directions the heading
    stays within about a degree; on the map alone it wanders as far as the encoders."""
    run = run_factory(seed=2)
    odometry = np.array(
        [
            abs(math.degrees(math.remainder(o.odom.theta - o.truth.theta, 2 * math.pi)))
            for o in run
            if o.truth is not None
        ]
    )
    settings = SlamSettings(particles=30, seed=0)
    with_walls = heading_errors_deg(SlamEngine(ir_sensor, settings), run)
    map_only = heading_errors_deg(
        SlamEngine(ir_sensor, SlamSettings(particles=30, seed=0, rectilinear_walls=False)), run
    )
    assert odometry.max() > 3.0
    assert with_walls.max() < 2.0
    assert with_walls.max() < 0.5 * map_only.max()


def test_the_heading_holds_when_the_robot_slips_more_than_the_model_says(
    run_factory: Callable[..., list[Observation]], ir_sensor: SensorGeometry
) -> None:
    """7.5 % turn noise, four times what the defaults were measured on: the doubled heading
    noise of the motion model keeps particles near the true heading (at the measured noise,
    up to 4.7 degrees off on these runs)."""
    for seed in (1, 2, 3, 4):
        run = run_factory(seed=seed, odom_noise=1.5)
        errors = heading_errors_deg(SlamEngine(ir_sensor, SlamSettings(particles=30, seed=0)), run)
        assert errors.max() < 3.0, seed
