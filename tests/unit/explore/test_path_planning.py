import math

import numpy as np
import pytest

from backend.explore.grid_view import FREE, OCCUPIED, UNKNOWN, CellGrid
from backend.explore.path_planning import GridPlanner, Path

RES = 0.01
RADIUS_M = 0.07
MARGIN_M = 0.02


def room(width_m: float, height_m: float) -> np.ndarray:
    """Classes of a free room, 1 cm cells, with a one-cell wall all round (rows-down)."""
    classes = np.full((round(height_m / RES), round(width_m / RES)), FREE, dtype=np.int8)
    classes[[0, -1], :] = OCCUPIED
    classes[:, [0, -1]] = OCCUPIED
    return classes


def fill(classes: np.ndarray, x0: float, x1: float, y0: float, y1: float, value: int) -> None:
    """Set the cells of the map-frame rectangle [x0, x1) x [y0, y1) (origin at the lower left)."""
    rows = classes.shape[0]
    classes[rows - round(y1 / RES) : rows - round(y0 / RES), round(x0 / RES) : round(x1 / RES)] = (
        value
    )


def planner(classes: np.ndarray, **options: float) -> GridPlanner:
    grid = CellGrid(classes, origin_xy_m=(0.0, 0.0), resolution_m=RES)
    return GridPlanner(grid, robot_radius_m=RADIUS_M, margin_m=MARGIN_M, **options)


def sampled(path: Path, step_m: float = 0.005) -> np.ndarray:
    """Points along the path's segments, ``step_m`` apart."""
    points = [path.waypoints_m[:1]]
    for a, b in zip(path.waypoints_m[:-1], path.waypoints_m[1:], strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step_m))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        points.append(a + t * (b - a))
    return np.concatenate(points)


def clearance_m(classes: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """Exact distance from each point to the nearest occupied cell (a square), brute force."""
    rows, cols = np.nonzero(classes == OCCUPIED)
    x_lo = cols * RES
    y_lo = (classes.shape[0] - 1 - rows) * RES
    dx = np.maximum(np.maximum(x_lo[None] - points_m[:, :1], points_m[:, :1] - x_lo[None] - RES), 0)
    dy = np.maximum(np.maximum(y_lo[None] - points_m[:, 1:], points_m[:, 1:] - y_lo[None] - RES), 0)
    return np.hypot(dx, dy).min(axis=1)


def assert_clear(classes: np.ndarray, path: Path) -> None:
    """The whole disc stays clear of every wall cell, with the margin, along every segment."""
    assert clearance_m(classes, sampled(path)).min() >= RADIUS_M + MARGIN_M - 1e-9


def test_the_shortest_path_goes_around_an_obstacle() -> None:
    classes = room(1.0, 0.8)
    fill(classes, 0.4, 0.6, 0.0, 0.4, OCCUPIED)  # a block standing on the bottom wall
    start, goal = (0.15, 0.15), (0.85, 0.15)
    path = planner(classes, wall_cost=0.0).plan(start, goal)
    assert path is not None
    assert tuple(path.waypoints_m[0]) == start
    assert path.waypoints_m[-1] == pytest.approx(goal, abs=RES)
    assert_clear(classes, path)
    # Over the top of the block, with the inflation: no lower than its top plus radius + margin.
    top_m = 0.4 + RADIUS_M + MARGIN_M
    assert sampled(path)[:, 1].max() >= top_m - RES
    # Nearly as short as the taut string over the block's corners, inflated as the planner
    # does it (radius, margin, and a cell diagonal for any point of a cell).
    planned_top_m = top_m + math.sqrt(2.0) * RES
    taut_m = math.dist(start, (0.4, planned_top_m)) + 0.2 + math.dist((0.6, planned_top_m), goal)
    assert path.length_m <= 1.06 * taut_m
    assert len(path.waypoints_m) <= 8  # straight segments, not a staircase of cells


@pytest.mark.parametrize("gap_m", [0.06, 0.12, 0.139])
def test_no_path_through_a_gap_narrower_than_the_robot(gap_m: float) -> None:
    classes = room(1.0, 0.6)
    fill(classes, 0.49, 0.52, 0.0, 0.3 - gap_m / 2, OCCUPIED)  # a dividing wall with a gap
    fill(classes, 0.49, 0.52, 0.3 + gap_m / 2, 0.6, OCCUPIED)
    assert planner(classes).plan((0.2, 0.3), (0.8, 0.3)) is None


def test_a_path_goes_through_a_gap_the_robot_fits_through() -> None:
    classes = room(1.0, 0.6)
    fill(classes, 0.49, 0.52, 0.0, 0.15, OCCUPIED)
    fill(classes, 0.49, 0.52, 0.45, 0.6, OCCUPIED)
    path = planner(classes).plan((0.2, 0.15), (0.8, 0.45))
    assert path is not None
    assert_clear(classes, path)
    crossing = sampled(path)
    crossing = crossing[np.abs(crossing[:, 0] - 0.505) < 0.005]
    assert ((crossing[:, 1] > 0.15) & (crossing[:, 1] < 0.45)).all()


def test_unreachable_goals_and_starts_are_reported_as_such() -> None:
    classes = room(1.0, 0.6)
    fill(classes, 0.6, 0.9, 0.2, 0.5, OCCUPIED)  # a closed box...
    fill(classes, 0.63, 0.87, 0.23, 0.47, FREE)  # ...with room inside
    plan = planner(classes, wall_cost=0.0)
    assert plan.plan((0.2, 0.3), (0.75, 0.35)) is None  # inside the box
    assert plan.plan((0.2, 0.3), (0.61, 0.3)) is None  # in its wall
    assert plan.plan((0.2, 0.3), (0.2, 0.05)) is None  # closer to a wall than the robot allows
    assert plan.plan((0.2, 0.3), (3.0, 0.3)) is None  # off the map
    assert plan.wavefront((0.02, 0.02)) is None  # the robot cannot start in a corner
    wave = plan.wavefront((0.2, 0.3))
    assert wave is not None
    assert math.isinf(wave.cost_to((0.75, 0.35)))
    assert wave.cost_to((0.4, 0.3)) == pytest.approx(0.2, rel=0.05)


def test_unknown_space_is_blocked_unless_it_may_be_crossed_at_a_cost() -> None:
    classes = room(1.0, 0.6)
    fill(classes, 0.4, 0.6, 0.01, 0.59, UNKNOWN)  # a band never seen
    assert planner(classes).plan((0.2, 0.3), (0.8, 0.3)) is None
    path = planner(classes, unknown_cost=3.0, wall_cost=0.0).plan((0.2, 0.3), (0.8, 0.3))
    assert path is not None
    assert path.cost == pytest.approx(0.2 + 3 * 0.2 + 0.2, rel=0.02)
    assert len(path.waypoints_m) == 2  # one straight segment


def test_paths_keep_away_from_walls_when_there_is_room() -> None:
    classes = room(2.0, 0.6)
    start, goal = (0.2, 0.12), (1.8, 0.12)  # both close to the bottom wall
    along_the_wall = planner(classes, wall_cost=0.0).plan(start, goal)
    away = planner(classes).plan(start, goal)
    assert along_the_wall is not None and away is not None
    assert sampled(along_the_wall)[:, 1].max() < 0.13  # straight along the wall
    assert sampled(away)[:, 1].max() > 0.25  # out towards the middle, where walls cost nothing
    assert away.length_m < 1.15 * along_the_wall.length_m
    assert_clear(classes, away)


def test_one_wavefront_costs_every_cell() -> None:
    classes = room(1.0, 0.6)
    wave = planner(classes, wall_cost=0.0).wavefront((0.5, 0.3))
    assert wave is not None
    costs = [wave.cost_to(p) for p in [(0.7, 0.3), (0.5, 0.45), (0.3, 0.3)]]
    assert costs == pytest.approx([0.2, 0.15, 0.2], abs=0.01)
    assert wave.reachable.sum() == np.isfinite(wave.cost).sum() > 0
