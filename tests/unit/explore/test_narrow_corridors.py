"""Planning on the view of a live-like map: single-cell IR rays, walls of single hits."""

import math

import numpy as np
import pytest

from backend.explore.grid_view import CellGrid, exploration_view
from backend.explore.path_planning import GridPlanner, Path
from backend.slam.grid_map import OccupancyGrid

RES = 0.01
RADIUS_M = 0.07
HIT = 0.85  # one hit: a wall block needs two
MISS = -0.4  # one free pass
# The lower wall's face: the corridor's centre line falls on a boundary of the 4 cm cells.
WALL_Y_M = 0.07


def corridor_map(width_m: float, length_m: float = 1.2) -> tuple[OccupancyGrid, np.ndarray]:
    """A straight corridor along x between two walls ``width_m`` apart, mapped as the EV3 maps
    it: scans every 10 cm along the centre line, 36 one-cell rays each, a hit where a ray meets
    a wall, and hits one cell off the wall at times (the pose jitters). Returns the map and the
    wall cells (rows, cols) that the rays hit."""
    rows, cols = round((width_m + 0.1) / RES), round(length_m / RES)
    log_odds = np.zeros((rows, cols))
    lower_row, upper_row = (
        rows - 1 - round(WALL_Y_M / RES) + 1,
        rows - 1 - round((WALL_Y_M + width_m) / RES),
    )
    centre_y = WALL_Y_M + width_m / 2
    for x0 in np.arange(0.1, length_m - 0.05, 0.1):
        for k in range(36):
            angle = math.radians(10.0 * k + 5.0 * (round(x0 * 10) % 2))
            for step in range(1, 400):
                x = x0 + step * 0.5 * RES * math.cos(angle)
                y = centre_y + step * 0.5 * RES * math.sin(angle)
                row, col = rows - 1 - math.floor(y / RES), math.floor(x / RES)
                if not (0 <= col < cols) or not (upper_row <= row <= lower_row):
                    break
                if row in (upper_row, lower_row):
                    jitter = 1 if (col % 3 == 0) else 0  # a third of the hits land a cell short
                    row += jitter if row == upper_row else -jitter
                    log_odds[row, col] += HIT
                    break
                log_odds[row, col] = min(log_odds[row, col], MISS)
    grid = OccupancyGrid(
        log_odds=log_odds.astype(np.float32),
        origin_xy_m=(0.0, 0.0),
        resolution_m=RES,
        occupied_log_odds=1.2,
        free_log_odds=-0.35,
    )
    return grid, np.argwhere(log_odds > 0.0)


def plan(grid: OccupancyGrid, start: tuple[float, float], goal: tuple[float, float]) -> Path | None:
    view = exploration_view(grid, cell_m=0.04)
    planner = GridPlanner(view, robot_radius_m=RADIUS_M, margin_m=0.01, shortcut_margin_m=0.01)
    return planner.plan(start, goal)


def distance_to_hits_m(hits: np.ndarray, rows: int, points_m: np.ndarray) -> float:
    """Exact distance from the points to the nearest hit cell (a square)."""
    x_lo = hits[:, 1] * RES
    y_lo = (rows - 1 - hits[:, 0]) * RES
    px, py = points_m[:, :1], points_m[:, 1:]
    dx = np.maximum(np.maximum(x_lo[None] - px, px - x_lo[None] - RES), 0.0)
    dy = np.maximum(np.maximum(y_lo[None] - py, py - y_lo[None] - RES), 0.0)
    return float(np.hypot(dx, dy).min())


def sampled(path: Path, step_m: float = 0.005) -> np.ndarray:
    points = [path.waypoints_m[:1]]
    for a, b in zip(path.waypoints_m[:-1], path.waypoints_m[1:], strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step_m))
        points.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(points)


def test_a_path_runs_down_a_26_cm_corridor_of_sparse_hits_and_rays() -> None:
    grid, hits = corridor_map(0.26)
    centre_y = WALL_Y_M + 0.13
    path = plan(grid, (0.1, centre_y), (1.1, centre_y))
    assert path is not None
    assert path.waypoints_m[-1][0] == pytest.approx(1.1, abs=0.04)
    # The disc keeps clear of every hit, jittered ones included.
    assert distance_to_hits_m(hits, grid.log_odds.shape[0], sampled(path)) >= RADIUS_M


def test_whole_cell_clearance_bounds_close_that_corridor() -> None:
    """The bound for every point of a 4 cm cell loses up to a cell on each side: planning on
    it alone (as before the centre bounds) finds no way down the corridor."""
    grid, _ = corridor_map(0.26)
    view = exploration_view(grid, cell_m=0.04)
    whole_cells = CellGrid(
        view.classes, view.origin_xy_m, view.resolution_m, view.free_share, view.wall_distance_m
    )
    planner = GridPlanner(whole_cells, robot_radius_m=RADIUS_M, margin_m=0.01)
    assert planner.plan((0.1, WALL_Y_M + 0.13), (1.1, WALL_Y_M + 0.13)) is None


@pytest.mark.parametrize("width_m", [0.12, 0.139])
def test_no_path_down_a_corridor_narrower_than_the_robot(width_m: float) -> None:
    grid, _ = corridor_map(width_m)
    centre_y = WALL_Y_M + width_m / 2
    assert plan(grid, (0.1, centre_y), (1.1, centre_y)) is None
