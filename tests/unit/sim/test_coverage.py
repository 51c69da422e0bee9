"""The coverage figure: the reachable floor of a world, and the share a map marks known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim.coverage import coverage, reachable_floor
from backend.sim.world import World
from backend.slam.grid_map import OccupancyGrid
from backend.slam.pose import Pose

RES_M = 0.01


def two_rooms() -> World:
    """A 1.0 x 0.6 m room with 2 cm walls, and in its right end a closed box 11 cm wide in
    which the robot starts."""
    walls = np.zeros((60, 100), dtype=bool)
    walls[:2, :] = walls[-2:, :] = walls[:, :2] = walls[:, -2:] = True
    walls[:, 85:87] = True  # the box: columns 87 … 97
    return World(walls, RES_M, (0.5, -0.3), Pose(1.425, 0.0, 0.0))


def world_as_map(world: World, known: np.ndarray | None = None) -> OccupancyGrid:
    """The true walls as a map in the world frame (``known``: the cells it has seen)."""
    log_odds = np.where(world.occupied, 3.0, -3.0).astype(np.float32)
    if known is not None:
        log_odds[~known] = 0.0
    return OccupancyGrid(log_odds, world.origin, world.resolution_m, 1.0, -1.0)


def test_the_floor_is_where_the_robot_fits_connected_to_the_start() -> None:
    world = two_rooms()
    start_in_left = World(world.occupied, RES_M, world.origin, Pose(0.7, 0.0, 0.0))
    floor = reachable_floor(start_in_left, robot_radius_m=0.07)
    rows, cols = np.nonzero(floor.mask)
    # 7 cm of clearance to the wall cells' edges: columns 9 … 77 (walls end at column 1 and
    # start at 85), rows 9 … 50; the closed box on the right is another region.
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (9, 77, 9, 50)
    assert floor.cell_count == 69 * 42
    x, y = world.center_of(rows, cols)
    np.testing.assert_allclose(floor.centres_m, np.column_stack([x, y]))
    # Started in the box: roomy enough for 4 cm, and then the floor is the box alone.
    box = reachable_floor(world, robot_radius_m=0.04)
    assert box.cell_count > 0 and np.nonzero(box.mask)[1].min() >= 87
    # Too narrow for 7 cm (a start the world's checks would refuse): the nearest region.
    np.testing.assert_array_equal(reachable_floor(world, 0.07).mask, floor.mask)
    assert reachable_floor(world, robot_radius_m=0.5).cell_count == 0  # room for no robot


def test_a_start_against_a_wall_takes_the_nearest_roomy_region() -> None:
    world = two_rooms()
    at_wall = World(world.occupied, RES_M, world.origin, Pose(0.53, 0.0, 0.0))
    roomy = World(world.occupied, RES_M, world.origin, Pose(0.7, 0.0, 0.0))
    np.testing.assert_array_equal(
        reachable_floor(at_wall, 0.07).mask, reachable_floor(roomy, 0.07).mask
    )


def test_coverage_is_the_known_share_of_the_floor() -> None:
    world = World(two_rooms().occupied, RES_M, (0.5, -0.3), Pose(0.7, 0.0, 0.0))
    floor = reachable_floor(world, 0.07)
    assert coverage(floor, world_as_map(world)) == 1.0
    nothing = np.zeros(world.occupied.shape, dtype=bool)
    assert coverage(floor, world_as_map(world, known=nothing)) == 0.0
    # Known up to x = 0.5 + 0.36 m (column 36): columns 9 … 35 of the floor's 9 … 77.
    left = np.zeros(world.occupied.shape, dtype=bool)
    left[:, :36] = True
    assert coverage(floor, world_as_map(world, known=left)) == pytest.approx(27 / 69)
    # A map cell the map has never placed (outside its grid) is unknown.
    cropped = world_as_map(world)
    small = OccupancyGrid(cropped.log_odds[:, :36], world.origin, RES_M, 1.0, -1.0)
    assert coverage(floor, small) == pytest.approx(27 / 69)
    # Occupied counts as known: a wall drawn across the floor is known floor.
    assert coverage(floor, world_as_map(world, known=left | world.occupied)) == pytest.approx(
        27 / 69
    )
    assert math.isnan(coverage(reachable_floor(world, 0.5), world_as_map(world)))


def test_a_map_in_another_frame_is_placed_by_its_pose_in_the_world() -> None:
    """The map of a run that started at the origin, placed by the true start pose."""
    world = World(two_rooms().occupied, RES_M, (0.5, -0.3), Pose(0.7, 0.0, 0.0))
    floor = reachable_floor(world, 0.07)
    left = np.zeros(world.occupied.shape, dtype=bool)
    left[:, :36] = True
    in_world = world_as_map(world, known=left)
    # The same grid in a frame turned by 90° about a start at (0.7, 0): the image turns with
    # it (rows become columns), and its origin moves to the turned lower-left corner.
    start = Pose(0.7, 0.0, math.pi / 2)
    turned = np.ascontiguousarray(np.rot90(in_world.log_odds, k=-1))
    corner_x, corner_y = world.origin[0] - start.x, world.origin[1] - start.y
    # world → map: rotate by -90°: (x, y) → (y, -x); the image's top-left becomes lower-left
    origin = (corner_y, -(corner_x + world.width_m))
    grid = OccupancyGrid(turned, origin, RES_M, 1.0, -1.0)
    assert coverage(floor, grid, start) == pytest.approx(27 / 69)
    assert coverage(floor, grid) < 0.2  # placed as if it were in the world frame: wrong
