"""The virtual EV3: kinematics and encoders, noise, collisions, scans and determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim.ev3 import DriveNoise, VirtualEV3
from backend.sim.sensors import InfraredProximitySensor, Lidar
from backend.sim.world import World
from backend.slam.geometry import RobotGeometry
from backend.slam.pose import Pose, wrap_angle

WHEEL_D_M = 0.056
TRACK_M = 0.12
RADIUS_M = 0.07


def counts_for(distance_m: float) -> float:
    """Tacho degrees for a wheel travelling ``distance_m``."""
    return distance_m / (math.pi * WHEEL_D_M) * 360.0


def room(rows: int = 200, cols: int = 300, wall_col: int | None = 200) -> World:
    """A 3 m x 2 m room at 1 cm per cell, optionally with a 1-cell wall at x = wall_col cm."""
    occupied = np.zeros((rows, cols), dtype=bool)
    if wall_col is not None:
        occupied[:, wall_col] = True
    return World(occupied=occupied, resolution_m=0.01, origin=(0.0, 0.0), start=Pose(0.5, 0.5, 0.0))


def exact_robot(world: World, **kwargs) -> VirtualEV3:
    return VirtualEV3(world, noise=DriveNoise.none(), **kwargs)


def disc_clearance_m(world: World, x_m: float, y_m: float) -> float:
    """Exact distance from a point to the nearest wall square (including outside the image)."""
    occupied_up = np.pad(world.occupied[::-1], 1, constant_values=True)
    rows_up, cols = np.nonzero(occupied_up)
    res = world.resolution_m
    x_lo = world.origin[0] + (cols - 1) * res
    y_lo = world.origin[1] + (rows_up - 1) * res
    dx = np.maximum(np.maximum(x_lo - x_m, x_m - x_lo - res), 0.0)
    dy = np.maximum(np.maximum(y_lo - y_m, y_m - y_lo - res), 0.0)
    return float(np.sqrt(dx * dx + dy * dy).min())


# --- kinematics and encoders -------------------------------------------------------------------


def test_starts_at_the_world_start_with_zero_counts() -> None:
    ev3 = exact_robot(room())
    assert ev3.true_pose == Pose(0.5, 0.5, 0.0)
    assert ev3.encoder_counts == (0, 0)
    assert ev3.time_s == 0.0
    assert not ev3.bumped


def test_move_straight() -> None:
    ev3 = exact_robot(room())
    assert ev3.move(0.5) is False
    x, y, theta = ev3.true_pose
    assert x == pytest.approx(1.0, abs=1e-9)
    assert y == pytest.approx(0.5, abs=1e-12)
    assert theta == pytest.approx(0.0, abs=1e-12)
    expected = round(counts_for(0.5))  # 1023.14 degrees
    assert expected == 1023
    assert ev3.encoder_counts == (expected, expected)
    assert ev3.time_s == pytest.approx(5.0)  # at the default 0.1 m/s


def test_move_backwards_counts_down() -> None:
    ev3 = exact_robot(room())
    ev3.move(-0.2, speed_m_per_s=0.05)
    assert ev3.true_pose.x == pytest.approx(0.3, abs=1e-9)
    assert ev3.encoder_counts == (-round(counts_for(0.2)), -round(counts_for(0.2)))
    assert ev3.time_s == pytest.approx(4.0)


def test_rotate_quarter_turn() -> None:
    ev3 = exact_robot(room())
    assert ev3.rotate(math.pi / 2) is False
    x, y, theta = ev3.true_pose
    assert (x, y) == pytest.approx((0.5, 0.5), abs=1e-12)
    assert theta == pytest.approx(math.pi / 2, abs=1e-9)
    wheel = counts_for(math.pi / 2 * TRACK_M / 2)  # 192.86 degrees each, opposite signs
    assert ev3.encoder_counts == (-round(wheel), round(wheel)) == (-193, 193)
    ev3.rotate(-math.pi)
    assert ev3.true_pose.theta == pytest.approx(-math.pi / 2, abs=1e-9)
    assert ev3.encoder_counts == (round(wheel), -round(wheel))


def test_drive_on_an_arc_matches_the_closed_form() -> None:
    ev3 = exact_robot(room(wall_col=None), start=Pose(1.5, 0.3, 0.0))
    ev3.drive(100.0, 200.0, 2.0)  # left wheel 200 degrees, right wheel 400 degrees
    left_m = 200.0 / 360.0 * math.pi * WHEEL_D_M
    right_m = 400.0 / 360.0 * math.pi * WHEEL_D_M
    turn = (right_m - left_m) / TRACK_M
    radius = (left_m + right_m) / 2.0 / turn
    x, y, theta = ev3.true_pose
    assert theta == pytest.approx(turn, abs=1e-9)
    assert x == pytest.approx(1.5 + radius * math.sin(turn), abs=1e-9)
    assert y == pytest.approx(0.3 + radius * (1.0 - math.cos(turn)), abs=1e-9)
    assert ev3.encoder_counts == (200, 400)
    assert ev3.time_s == pytest.approx(2.0)


def test_drive_rejects_bad_durations() -> None:
    ev3 = exact_robot(room())
    with pytest.raises(ValueError):
        ev3.drive(100.0, 100.0, -1.0)
    with pytest.raises(ValueError):
        ev3.move(0.1, speed_m_per_s=0.0)


# --- noise ---------------------------------------------------------------------------------------


def test_slip_moves_the_truth_but_not_the_encoders() -> None:
    world = room(wall_col=None)
    exact = exact_robot(world)
    slipping = VirtualEV3(world, noise=DriveNoise(slip_sd=0.05, wheel_slip_sd=0.01))
    for ev3 in (exact, slipping):
        ev3.move(0.8)
        ev3.rotate(math.pi / 2)
        ev3.move(0.6)
    assert slipping.encoder_counts == exact.encoder_counts
    error_m = math.dist(slipping.true_pose[:2], exact.true_pose[:2])
    assert 0.001 < error_m < 0.3
    assert slipping.true_pose.theta != pytest.approx(exact.true_pose.theta, abs=1e-6)


def test_slip_is_proportional_to_distance() -> None:
    """The spread of where a straight move ends grows linearly with the distance driven."""
    world = room(rows=100, cols=300, wall_col=None)
    noise = DriveNoise(slip_sd=0.02, wheel_slip_sd=0.0, heading_drift_sd_rad_per_m=0.0)
    spreads = []
    for distance_m in (0.5, 2.0):
        ends = []
        for seed in range(200):
            ev3 = VirtualEV3(world, noise=noise, seed=seed, start=Pose(0.5, 0.5, 0.0))
            ev3.move(distance_m, speed_m_per_s=1.0)
            assert ev3.true_pose.theta == pytest.approx(0.0, abs=1e-12)  # shared slip only
            ends.append(ev3.true_pose.x - 0.5)
        spreads.append(float(np.std(ends)))
    assert spreads[0] == pytest.approx(0.02 * 0.5, rel=0.15)
    assert spreads[1] / spreads[0] == pytest.approx(4.0, rel=1e-6)  # same draws, 4x the lever


def test_own_wheel_slip_bends_a_straight_move() -> None:
    noise = DriveNoise(slip_sd=0.0, wheel_slip_sd=0.01, heading_drift_sd_rad_per_m=0.0)
    headings = []
    world = room(wall_col=None)
    for seed in range(200):
        ev3 = VirtualEV3(world, noise=noise, seed=seed)
        ev3.move(1.0, speed_m_per_s=1.0)
        headings.append(ev3.true_pose.theta)
    # turn = 1 m * (e_right - e_left) / track: sd = sqrt(2) * 0.01 / 0.12 rad.
    assert float(np.std(headings)) == pytest.approx(math.sqrt(2) * 0.01 / TRACK_M, rel=0.15)


def test_default_noise_is_a_few_percent() -> None:
    ends, headings = [], []
    world = room(wall_col=None)
    for seed in range(200):
        ev3 = VirtualEV3(world, seed=seed)
        ev3.move(1.0, speed_m_per_s=1.0)
        ends.append(ev3.true_pose.x - 0.5)
        headings.append(ev3.true_pose.theta)
    assert float(np.std(ends)) == pytest.approx(0.02, rel=0.2)
    assert float(np.std(headings)) == pytest.approx(math.radians(1.8), rel=0.25)


def test_heading_drift_turns_a_straight_move() -> None:
    world = room(wall_col=None)
    noise = DriveNoise(slip_sd=0.0, wheel_slip_sd=0.0, heading_drift_sd_rad_per_m=0.1)
    ev3 = VirtualEV3(world, noise=noise, seed=3)
    ev3.move(1.0)
    assert abs(ev3.true_pose.theta) > 1e-4
    assert ev3.encoder_counts == (round(counts_for(1.0)),) * 2


def test_systematic_axle_track_error() -> None:
    noise = DriveNoise(
        slip_sd=0.0, wheel_slip_sd=0.0, heading_drift_sd_rad_per_m=0.0, axle_track_scale=1.1
    )
    ev3 = VirtualEV3(room(), noise=noise)
    ev3.rotate(math.pi / 2)
    assert ev3.true_pose.theta == pytest.approx(math.pi / 2 / 1.1, abs=1e-9)


def test_systematic_wheel_diameter_error_bends_the_path() -> None:
    noise = DriveNoise(
        slip_sd=0.0,
        wheel_slip_sd=0.0,
        heading_drift_sd_rad_per_m=0.0,
        right_wheel_diameter_scale=1.01,
    )
    ev3 = VirtualEV3(room(wall_col=None), noise=noise)
    ev3.move(1.0)
    expected_turn = 1.0 * 0.01 / TRACK_M  # the right wheel travels 1 % further
    assert ev3.true_pose.theta == pytest.approx(expected_turn, abs=1e-9)
    assert ev3.true_pose.y > 0.5


# --- collisions ----------------------------------------------------------------------------------


def test_driving_at_a_wall_stops_touching_it() -> None:
    world = room()  # wall face at x = 2.00 m
    ev3 = exact_robot(world)
    assert ev3.move(2.0) is True
    assert ev3.bumped
    x = ev3.true_pose.x
    assert 2.0 - RADIUS_M - 1e-6 <= x <= 2.0 - RADIUS_M
    assert disc_clearance_m(world, x, 0.5) >= RADIUS_M
    driven_m = x - 0.5
    assert ev3.encoder_counts == (round(counts_for(driven_m)),) * 2  # the motors stalled
    assert ev3.time_s == pytest.approx(driven_m / 0.1, rel=1e-6)
    # Pushing again goes nowhere; backing off works.
    assert ev3.move(0.1) is True
    assert ev3.true_pose.x == pytest.approx(x, abs=1e-6)
    assert ev3.move(-0.1) is False
    assert not ev3.bumped


def test_glancing_into_a_corner_never_overlaps() -> None:
    occupied = np.zeros((200, 300), dtype=bool)
    occupied[:, 200] = True
    occupied[40, :] = True  # a wall along y = 1.59 .. 1.60
    world = World(occupied=occupied, resolution_m=0.01, origin=(0.0, 0.0), start=Pose(0.5, 0.5, 0))
    for seed, heading in enumerate((0.3, 0.7, 1.0, 1.3)):
        ev3 = VirtualEV3(world, seed=seed, start=Pose(1.0, 0.8, heading))
        assert ev3.move(3.0, speed_m_per_s=0.5) is True
        x, y, _ = ev3.true_pose
        clearance = disc_clearance_m(world, x, y)
        assert RADIUS_M <= clearance <= RADIUS_M + 1e-6


def test_never_passes_through_a_one_pixel_wall_even_fast() -> None:
    world = room(wall_col=100)  # one pixel thick, from x = 1.00 to 1.01
    for radius_m in (RADIUS_M, 0.002):
        robot = RobotGeometry(radius_m=radius_m)
        for speed in (3000.0, 20_000.0):  # wheel degrees per second: 1.5 and 9.8 m/s
            ev3 = VirtualEV3(world, robot=robot, noise=DriveNoise.none(), start=Pose(0.5, 0.5, 0))
            assert ev3.drive(speed, speed, 1.0) is True
            assert ev3.true_pose.x <= 1.0 - radius_m
            assert ev3.true_pose.x > 1.0 - radius_m - 1e-6


def test_turning_against_a_wall_never_bumps() -> None:
    """Own-wheel slip shifts the centre a little on every turn, towards the wall half the time;
    the wall holds the robot there instead of stalling the turn."""
    world = room()
    for seed in range(5):
        ev3 = VirtualEV3(world, noise=DriveNoise(wheel_slip_sd=0.02), seed=seed)
        ev3.move(3.0)
        assert ev3.bumped
        x, y, _ = ev3.true_pose
        for _ in range(4):
            before = ev3.true_pose.theta
            assert ev3.rotate(math.pi / 2) is False
            assert wrap_angle(ev3.true_pose.theta - before) == pytest.approx(math.pi / 2, abs=0.1)
            assert disc_clearance_m(world, *ev3.true_pose[:2]) >= RADIUS_M
        assert math.dist(ev3.true_pose[:2], (x, y)) < 0.01


def test_start_in_a_wall_is_rejected() -> None:
    world = room()
    with pytest.raises(ValueError, match="into a wall"):
        VirtualEV3(world, start=Pose(1.95, 0.5, 0.0))
    with pytest.raises(ValueError):
        VirtualEV3(world, start=Pose(-1.0, 0.5, 0.0))
    VirtualEV3(world, start=Pose(2.0 - RADIUS_M, 0.5, 0.0))  # touching is allowed


# --- scans ---------------------------------------------------------------------------------------


def test_scan_takes_time_and_does_not_move_the_robot() -> None:
    ev3 = VirtualEV3(room(), seed=5)
    ev3.move(0.3)
    pose, counts, t = ev3.true_pose, ev3.encoder_counts, ev3.time_s
    ranges = ev3.scan()
    assert ranges.shape == (36,)
    assert ev3.true_pose == pose
    assert ev3.encoder_counts == counts
    assert ev3.time_s == pytest.approx(t + InfraredProximitySensor().scan_duration_s)
    assert ev3.time_s - t == pytest.approx(4.7167, abs=1e-3)
    lidar = VirtualEV3(room(), sensor=Lidar())
    lidar.scan()
    assert lidar.time_s == pytest.approx(0.1)


def test_scan_reads_the_true_ranges_from_the_sensor_position() -> None:
    exact_lidar = Lidar(beam_count=4, noise_sd_m=0.0, max_range_m=3.0)
    world = room(wall_col=100)  # wall face at x = 1.00; room 2 m high
    ev3 = exact_robot(world, sensor=exact_lidar, start=Pose(0.505, 0.5, 0.0))
    np.testing.assert_allclose(ev3.scan(), [0.495, 1.5, 0.505, 0.5], atol=1e-9)
    offset = Lidar(beam_count=4, noise_sd_m=0.0, max_range_m=3.0, offset_m=(0.03, 0.0))
    turned = exact_robot(world, sensor=offset, start=Pose(0.505, 0.5, math.pi / 2))
    # Facing +y the sensor sits at (0.505, 0.53): forward 1.47, left 0.505, back 0.53, right 0.495.
    np.testing.assert_allclose(turned.scan(), [1.47, 0.505, 0.53, 0.495], atol=1e-9)


def test_ir_scan_sees_a_near_wall_and_nothing_far() -> None:
    world = room(wall_col=100)
    ev3 = VirtualEV3(world, seed=2, start=Pose(0.75, 1.0, 0.0))  # wall 0.25 m ahead
    ranges = ev3.scan()
    assert ranges[0] == pytest.approx(0.25, abs=0.03)
    assert np.isnan(ranges[18])  # 0.75 m behind: beyond the IR's 0.70 m


# --- determinism ---------------------------------------------------------------------------------


def run(seed: int) -> tuple[list[Pose], list[tuple[int, int]], list[np.ndarray], list[float]]:
    ev3 = VirtualEV3(room(wall_col=None), seed=seed, start=Pose(0.5, 1.0, 0.4))
    poses, counts, scans, times = [], [], [], []
    for step in range(6):
        scans.append(ev3.scan())
        ev3.move(0.25)
        assert not ev3.bumped  # a zigzag through open space: the commands are all carried out
        ev3.rotate(0.8 if step % 2 else -0.8)
        poses.append(ev3.true_pose)
        counts.append(ev3.encoder_counts)
        times.append(ev3.time_s)
    return poses, counts, scans, times


def test_same_seed_gives_the_same_run_bit_for_bit() -> None:
    a, b = run(7), run(7)
    assert a[0] == b[0]
    assert a[1] == b[1]
    assert a[3] == b[3]
    for scan_a, scan_b in zip(a[2], b[2], strict=True):
        np.testing.assert_array_equal(scan_a, scan_b)


def test_different_seeds_differ() -> None:
    a, b = run(7), run(8)
    assert a[0] != b[0]
    assert a[1] == b[1]  # the encoders count the commands, which are the same
    assert any(not np.array_equal(x, y, equal_nan=True) for x, y in zip(a[2], b[2], strict=True))
