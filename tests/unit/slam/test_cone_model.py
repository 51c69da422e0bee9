"""The cone model: where a sonar's echo came from, the free space of a whole cone, the
likelihood of a reading anywhere on its arc, and what it makes of a simulated run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.ev3.sensors import ultrasonic_geometry
from backend.slam.cone_model import (
    arc_offsets_rad,
    echo_offsets_rad,
    free_space_ranges,
    free_space_sensor,
    hit_endpoints,
)
from backend.slam.engine import SlamEngine
from backend.slam.geometry import EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.occupancy_mapping import InverseSensorModel, free_cells
from backend.slam.pose import Pose
from backend.slam.settings import SlamSettings

SONAR = ultrasonic_geometry()
HALF = SONAR.cone_half_angle_rad
WALL_Y = -0.15  # a long straight wall 15 cm to the right of a robot at the origin facing +x


def nearest_in_cone(axis_rad: float, cone_half_rad: float = HALF) -> float:
    """What a sonar at the origin reads off the wall y = WALL_Y (fine sub-rays, no noise)."""
    best = math.inf
    for a in np.linspace(axis_rad - cone_half_rad, axis_rad + cone_half_rad, 301):
        if math.sin(a) < -1e-9:
            best = min(best, WALL_Y / math.sin(a))
    return best if best < SONAR.max_range_m else math.nan


def wall_scan() -> np.ndarray:
    return np.array([nearest_in_cone(a) for a in SONAR.beam_angles_rad])


def test_the_ultrasonic_geometry_is_a_cone_and_says_so_in_the_header() -> None:
    assert SONAR.is_cone and HALF == EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD
    assert SensorGeometry.from_header(SONAR.to_header()) == SONAR
    old = {k: v for k, v in SONAR.to_header().items() if k != "cone_half_angle"}
    assert SensorGeometry.from_header(old).cone_half_angle_rad == HALF  # a log from before
    ir = SensorGeometry("ir", (0.0, 1.0), 0.7)
    assert not ir.is_cone and SensorGeometry.from_header(ir.to_header()) == ir
    for bad in (-0.1, 2.0, float("nan")):
        with pytest.raises(ValueError, match="cone_half_angle"):
            SensorGeometry.from_header({**SONAR.to_header(), "cone_half_angle": bad})


def test_the_arc_runs_edge_to_edge_with_the_axis_in_the_middle() -> None:
    offsets = arc_offsets_rad(SONAR)
    assert offsets[0] == pytest.approx(-HALF) and offsets[-1] == pytest.approx(HALF)
    assert offsets[offsets.size // 2] == pytest.approx(0.0)


def test_the_echo_comes_from_the_cone_edge_nearest_to_square_with_the_wall() -> None:
    ranges = wall_scan()
    offsets = echo_offsets_rad(SONAR, ranges)
    angles = np.asarray(SONAR.beam_angles_rad)
    for beam, axis in enumerate(angles):
        if not np.isfinite(ranges[beam]):
            continue
        bearing = math.remainder(axis, 2 * math.pi)
        normal_off = math.remainder(-math.pi / 2 - bearing, 2 * math.pi)  # wall's normal
        if abs(normal_off) <= HALF:
            assert offsets[beam] == 0.0, f"beam {beam}: the wall is square within the cone"
        elif abs(normal_off) > HALF + math.radians(20):  # the wall well aslant in the cone
            assert offsets[beam] == pytest.approx(math.copysign(HALF, normal_off)), beam


def test_hits_land_on_the_wall_where_the_axis_end_points_do_not() -> None:
    ranges = wall_scan()
    settings = SlamSettings.for_sensor(SONAR, particles=1)
    maps = settings.hit_maps(1)
    _ex, ey = hit_endpoints(
        maps, np.array([0]), np.zeros((1, 3)), ranges, SONAR, settings.occupied_log_odds
    )
    returned = np.isfinite(ranges)
    axes = np.asarray(SONAR.beam_angles_rad)[returned]
    axis_y = ranges[returned] * np.sin(axes)
    assert np.abs(ey[0] - WALL_Y).max() < 0.02  # every hit within 2 cm of the wall
    assert np.abs(axis_y - WALL_Y).max() > 0.10  # the axis end points: 10 cm and more off


def test_a_wall_already_in_the_map_draws_the_hit_to_it() -> None:
    """A reading square to a wall that the map already holds at the cone's edge: the hit
    goes there, not to the axis."""
    settings = SlamSettings.for_sensor(SONAR, particles=1)
    maps = settings.hit_maps(1)
    r = 0.5
    edge = HALF - 1e-3  # the map's wall, seen once before, at the cone's left edge
    cx, cy = maps.cell_of(np.array([r * math.cos(edge)]), np.array([r * math.sin(edge)]))
    maps.add(np.array([0]), cx, cy, 3.0, cells_unique=True)
    ranges = np.full(SONAR.beam_count, np.nan)
    ranges[0] = r  # beam 0 looks straight ahead; nothing else answers
    ex, ey = hit_endpoints(
        maps, np.array([0]), np.zeros((1, 3)), ranges, SONAR, settings.occupied_log_odds
    )
    assert math.atan2(ey[0, 0], ex[0, 0]) == pytest.approx(HALF, abs=1e-9)


def test_a_cone_clears_its_whole_width_up_to_the_echo_and_no_echo_clears_nothing() -> None:
    res = 0.01
    rays = free_space_sensor(SONAR, res)
    ranges = np.full(SONAR.beam_count, np.nan)
    ranges[0] = 0.6
    cleared = free_space_ranges(SONAR, rays, ranges)
    assert cleared.size == rays.beam_count and (cleared > 0).sum() == rays.beam_count // 36
    fx, fy = free_cells(np.zeros(3), ranges, SONAR, res, InverseSensorModel())
    free = set(zip(fx.tolist(), fy.tolist(), strict=True))
    for offset in (-0.9 * HALF, 0.0, 0.9 * HALF):  # across the cone, halfway out
        x, y = 0.3 * math.cos(offset), 0.3 * math.sin(offset)
        assert (math.floor(x / res), math.floor(y / res)) in free
    assert (math.floor(0.6 / res), 0) not in free  # the echo's cell is not cleared
    silent = np.full(SONAR.beam_count, np.nan)
    assert free_cells(np.zeros(3), silent, SONAR, res, InverseSensorModel())[0].size == 0


def test_the_cone_likelihood_prefers_the_true_heading() -> None:
    """A map holding the wall, and particles turned by up to 20 degrees: the true heading
    scores best (the axis end-point model pulls it towards where axis points meet walls)."""
    settings = SlamSettings.for_sensor(SONAR, particles=1)
    maps = settings.hit_maps(1)
    xs = np.arange(-1.0, 1.0, 0.01)
    cx, cy = maps.cell_of(xs, np.full(xs.size, WALL_Y))
    maps.add(np.zeros(xs.size, dtype=np.int64), cx, cy, 3.0, cells_unique=True)
    field = settings.likelihood_field(SONAR)
    turns = np.radians(np.arange(-20, 21, 5))
    poses = np.column_stack([np.zeros(turns.size), np.zeros(turns.size), turns])
    scores = field.log_likelihood(
        maps, np.zeros(turns.size, dtype=np.int64), poses, wall_scan(), SONAR
    )
    assert turns[int(np.argmax(scores))] == 0.0


def test_the_live_scan_points_of_a_cone_lie_on_the_wall() -> None:
    """What the dashboard draws as the scan: each echo at its bearing in the cone."""
    engine = SlamEngine(SONAR, SlamSettings.for_sensor(SONAR, particles=3, seed=1))
    points = engine.update(Observation(0.0, Pose(0.0, 0.0, 0.0), wall_scan())).scan_points_m
    seen = np.isfinite(points[:, 1])
    assert seen.sum() > 10 and np.abs(points[seen, 1] - WALL_Y).max() < 0.02
