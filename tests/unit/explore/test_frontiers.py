import numpy as np
import pytest

from backend.explore.frontiers import find_frontiers, frontier_mask
from backend.explore.grid_view import FREE, OCCUPIED, UNKNOWN, CellGrid

RES = 0.04
ROBOT_DIAMETER_M = 0.14  # 3.5 cells of 4 cm: clusters of 3 cells are too small


def room_half_known() -> CellGrid:
    """A walled room of 20 x 30 cells; the left half (columns 1-14) is seen free."""
    classes = np.full((20, 30), UNKNOWN, dtype=np.int8)
    classes[1:19, 1:15] = FREE
    classes[0, :15] = classes[19, :15] = classes[:, 0] = OCCUPIED
    return CellGrid(classes, origin_xy_m=(-0.2, -0.4), resolution_m=RES)


def test_the_frontier_of_a_half_known_room_is_the_edge_of_the_known_half() -> None:
    grid = room_half_known()
    frontiers = find_frontiers(grid, robot_diameter_m=ROBOT_DIAMETER_M)
    assert len(frontiers) == 1
    frontier = frontiers[0]
    assert frontier.size == 18
    assert set(frontier.cells[:, 1].tolist()) == {14}  # the last known column
    assert frontier.size_m == pytest.approx(18 * RES)
    # The goal is the cluster's middle, in map-frame metres.
    x_m = -0.2 + 14.5 * RES
    assert frontier.goal_m is not None
    assert frontier.goal_m[0] == pytest.approx(x_m)
    assert abs(frontier.goal_m[1] - frontier.centroid_m[1]) <= RES
    assert frontier.centroid_m == pytest.approx((x_m, -0.4 + 10 * RES))


def test_four_and_eight_adjacency_differ_at_a_corner() -> None:
    classes = np.full((3, 3), FREE, dtype=np.int8)
    classes[2, 2] = UNKNOWN
    assert frontier_mask(classes, adjacency=8)[1, 1]
    assert not frontier_mask(classes, adjacency=4)[1, 1]
    with pytest.raises(ValueError):
        frontier_mask(classes, adjacency=6)


def wall_with_gap(gap_cells: int) -> CellGrid:
    """A known room whose top wall (row 5) has a gap onto unknown space."""
    classes = np.full((16, 20), OCCUPIED, dtype=np.int8)
    classes[:5, :] = UNKNOWN
    classes[6:15, 1:19] = FREE
    classes[5, 8 : 8 + gap_cells] = FREE
    return CellGrid(classes, origin_xy_m=(0.0, 0.0), resolution_m=RES)


def test_a_gap_narrower_than_the_robot_gives_no_frontier_and_a_wide_one_does() -> None:
    assert find_frontiers(wall_with_gap(3), robot_diameter_m=ROBOT_DIAMETER_M) == []
    frontiers = find_frontiers(wall_with_gap(4), robot_diameter_m=ROBOT_DIAMETER_M)
    assert [f.size for f in frontiers] == [4]


def test_separate_frontiers_are_separate_clusters() -> None:
    classes = np.full((10, 30), UNKNOWN, dtype=np.int8)
    classes[:, 0:8] = FREE  # two known strips with unknown space between them
    classes[:, 20:30] = FREE
    classes[[0, -1], :] = OCCUPIED  # walls all round, else the grid's edges are frontiers too
    classes[:, [0, -1]] = OCCUPIED
    frontiers = find_frontiers(
        CellGrid(classes, (0.0, 0.0), RES), robot_diameter_m=ROBOT_DIAMETER_M
    )
    assert sorted(set(f.cells[:, 1].tolist()) for f in frontiers) == [{7}, {20}]


def test_the_goal_is_a_cell_the_robot_may_stand_on() -> None:
    grid = room_half_known()
    free_space = np.zeros(grid.shape, dtype=bool)
    free_space[2:6, 10:15] = True  # only the top of the frontier is reachable
    (frontier,) = find_frontiers(grid, robot_diameter_m=ROBOT_DIAMETER_M, free_space=free_space)
    assert frontier.goal_m == pytest.approx(grid.centre_m(5, 14))  # nearest to the centroid


def test_a_frontier_out_of_reach_gets_a_nearby_goal_or_none() -> None:
    grid = room_half_known()
    free_space = np.zeros(grid.shape, dtype=bool)
    free_space[8:12, 9:12] = True  # reachable cells three columns before the frontier
    (unreached,) = find_frontiers(grid, robot_diameter_m=ROBOT_DIAMETER_M, free_space=free_space)
    assert unreached.goal_m is None
    (seen_from_near,) = find_frontiers(
        grid, robot_diameter_m=ROBOT_DIAMETER_M, free_space=free_space, goal_reach_m=4 * RES
    )
    assert seen_from_near.goal_m is not None
    row, col = grid.cell_of(*seen_from_near.goal_m)
    assert free_space[row, col] and col == 11
    (too_far,) = find_frontiers(
        grid, robot_diameter_m=ROBOT_DIAMETER_M, free_space=free_space, goal_reach_m=2 * RES
    )
    assert too_far.goal_m is None


def test_a_fully_known_room_has_no_frontier() -> None:
    classes = np.full((10, 10), OCCUPIED, dtype=np.int8)
    classes[1:9, 1:9] = FREE
    assert find_frontiers(CellGrid(classes, (0.0, 0.0), RES), robot_diameter_m=0.14) == []
