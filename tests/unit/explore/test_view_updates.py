"""The incremental exploration view equals the full one, cell for cell, as the map changes."""

import math
from typing import Any

import numpy as np
import pytest

from backend.explore.frontier_explorer import ExplorerSettings, FrontierExplorer, FrontierPolicy
from backend.explore.grid_view import FREE, UNKNOWN, CellGrid, exploration_view
from backend.explore.path_planning import GridPlanner
from backend.explore.policy import run_policy
from backend.explore.view_updates import IncrementalView, planner_reach_m
from backend.links.sim_link import open_sim_link
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world
from backend.slam.engine import SlamEngine
from backend.slam.grid_map import OccupancyGrid
from backend.slam.settings import SlamSettings

RES = 0.01
HIT = 0.85  # one hit, below the occupied threshold of 1.2
MISS = -0.4  # one free pass, below the free threshold of -0.35
CAP_M = planner_reach_m(0.08, 0.01)  # the explorer's planner: radius 7 cm, margins 1 cm
ARRAYS = ("classes", "free_share", "wall_distance_m", "centre_wall_distance_m")
ARRAYS += ("fine_wall_distance_m",)


def occupancy(log_odds: np.ndarray, origin_xy_m: tuple[float, float] = (0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(
        log_odds=log_odds.astype(np.float32),
        origin_xy_m=origin_xy_m,
        resolution_m=RES,
        occupied_log_odds=1.2,
        free_log_odds=-0.35,
    )


def assert_same_view(got: CellGrid, expected: CellGrid) -> None:
    assert got.origin_xy_m == expected.origin_xy_m
    assert got.resolution_m == expected.resolution_m
    assert got.fine_resolution_m == expected.fine_resolution_m
    for name in ARRAYS:
        a, b = getattr(got, name), getattr(expected, name)
        assert a.shape == b.shape, name
        mismatches = np.argwhere(a != b)
        assert len(mismatches) == 0, f"{name} differs at {mismatches[:5].tolist()}"


def checked(views: IncrementalView, grid: OccupancyGrid, **settings: Any) -> CellGrid:
    """The incremental view, checked against the full one."""
    settings.setdefault("max_wall_distance_m", CAP_M)
    got = views.view(grid, **settings)
    assert_same_view(got, exploration_view(grid, **settings))
    return got


def trace(log_odds: np.ndarray, start: tuple[float, float], angle: float, length: float) -> None:
    """A ray as the mapper draws it, in cells: misses along, a hit at its end (if on the map)."""
    rows, cols = log_odds.shape
    cells: list[tuple[int, int]] = []
    for step in range(int(2 * length)):
        row = math.floor(start[0] - 0.5 * step * math.sin(angle))
        col = math.floor(start[1] + 0.5 * step * math.cos(angle))
        if not (0 <= row < rows and 0 <= col < cols):
            break
        if not cells or cells[-1] != (row, col):
            cells.append((row, col))
    if not cells:
        return
    for row, col in cells[:-1]:
        log_odds[row, col] = max(log_odds[row, col] + MISS, -2.0)
    log_odds[cells[-1]] += HIT


def random_edit(log_odds: np.ndarray, rng: np.random.Generator) -> None:
    """A scan's worth of change somewhere: a fan of rays, a wall seen, or a patch forgotten
    (the best particle changed and its map never saw it)."""
    rows, cols = log_odds.shape
    kind = rng.choice(["rays", "rays", "wall", "forget"])
    # A third of the edits start on the map's border row or column.
    if rng.random() < 0.3:
        row, col = (
            (float(rng.choice([0.5, rows - 0.5])), rng.uniform(0, cols))
            if rng.random() < 0.5
            else (rng.uniform(0, rows), float(rng.choice([0.5, cols - 0.5])))
        )
    else:
        row, col = rng.uniform(0, rows), rng.uniform(0, cols)
    if kind == "rays":
        for angle in rng.uniform(0, 2 * math.pi) + np.radians(10.0) * np.arange(rng.integers(1, 8)):
            trace(log_odds, (row, col), float(angle), float(rng.uniform(5, 60)))
    elif kind == "wall":
        angle, length = rng.uniform(0, math.pi), rng.uniform(3, 30)
        for t in np.arange(0, length, 0.5):
            r, c = math.floor(row + t * math.sin(angle)), math.floor(col + t * math.cos(angle))
            if 0 <= r < rows and 0 <= c < cols:
                log_odds[r, c] += HIT
    else:
        r, c = int(row), int(col)
        log_odds[r : r + rng.integers(2, 12), c : c + rng.integers(2, 12)] = 0.0


@pytest.mark.parametrize(("shape", "seed"), [((198, 243), 0), ((160, 200), 1), ((201, 160), 2)])
def test_the_view_equals_the_full_one_over_random_edits(shape: tuple[int, int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    log_odds = np.zeros(shape)
    for _ in range(30):  # a map to start from
        random_edit(log_odds, rng)
    views = IncrementalView()
    checked(views, occupancy(log_odds))
    kinds = []
    for _ in range(60):
        for _ in range(rng.integers(1, 3)):
            random_edit(log_odds, rng)
        checked(views, occupancy(log_odds))
        kinds.append(views.stats.kind)
    assert kinds.count("window") >= 40  # the windows were tried, not the fallback
    assert views.stats.distance_cells < log_odds.size


def test_edits_at_the_map_border_and_in_the_top_padding() -> None:
    log_odds = np.full((203, 161), MISS)  # neither side a multiple of the 4 cell blocks
    views = IncrementalView()
    checked(views, occupancy(log_odds))
    edits = [
        (slice(0, 1), slice(40, 90), 2 * HIT),  # a wall along the top row (in a padded block)
        (slice(100, 140), slice(160, 161), 2 * HIT),  # along the right column
        (slice(202, 203), slice(0, 30), 2 * HIT),  # along the bottom row
        (slice(0, 3), slice(100, 110), 0.0),  # unknown at the top edge: no hole, it touches
        (slice(50, 58), slice(0, 3), 0.0),  # the left edge: no hole either
        (slice(0, 3), slice(100, 110), MISS),  # seen again
        (slice(196, 203), slice(150, 161), 0.0),  # a corner
    ]
    for rows, cols, value in edits:
        log_odds[rows, cols] = value
        checked(views, occupancy(log_odds))
        assert views.stats.kind == "window"
    view = checked(views, occupancy(log_odds))
    assert view.classes[-1, -1] == UNKNOWN  # the corner touches the border: not a hole


def test_holes_that_appear_close_and_open() -> None:
    log_odds = np.full((240, 240), MISS)
    log_odds[:, 200:] = 0.0  # a large unknown region on the right, touching the border
    views = IncrementalView()
    checked(views, occupancy(log_odds))
    hole = (slice(100, 108), slice(100, 108))  # 2 x 2 view cells
    centre = (26, 26)  # a view cell inside it

    log_odds[hole] = 0.0  # the best particle's map never saw it: a small enclosed hole
    assert checked(views, occupancy(log_odds)).classes[centre] == FREE
    log_odds[100:104, 108:200] = 0.0  # a channel to the unknown region: no longer enclosed
    assert checked(views, occupancy(log_odds)).classes[centre] == UNKNOWN
    log_odds[100:104, 150:154] = MISS  # a ray cuts the channel: the hole is long now...
    assert checked(views, occupancy(log_odds)).classes[centre] == UNKNOWN
    log_odds[100:104, 112:150] = MISS  # ...until rays cut it short again
    assert checked(views, occupancy(log_odds)).classes[centre] == FREE
    # A ray across the unknown region cuts off a small piece of it far from the hole.
    log_odds[0:200, 200:240] = MISS
    log_odds[20:28, 208:216] = 0.0
    assert checked(views, occupancy(log_odds)).classes[6, 53] == FREE
    log_odds[hole] = MISS
    checked(views, occupancy(log_odds))
    assert views.stats.kind == "window"


def test_a_hole_of_the_largest_size_changes_at_its_far_end() -> None:
    """The farthest a change reaches: a hole of max_hole_cells view cells in a row, opened
    and closed at the cell beyond its end, changes at its other end nine cells away."""
    log_odds = np.full((200, 240), MISS)
    log_odds[:, 200:] = 0.0  # the unseen world on the right
    log_odds[100:104, 40:76] = 0.0  # view cells 10..18 of row 25
    log_odds[100:104, 80:200] = 0.0  # a corridor of unseen cells to the unseen world
    views = IncrementalView()
    assert checked(views, occupancy(log_odds)).classes[25, 10] == FREE
    log_odds[100:104, 76:80] = 0.0  # view cell 19 unseen too: the hole opens on the world
    assert checked(views, occupancy(log_odds)).classes[25, 10] == UNKNOWN
    assert views.stats.kind == "window"
    log_odds[100:104, 76:80] = MISS
    assert checked(views, occupancy(log_odds)).classes[25, 10] == FREE


def test_a_hole_across_the_edge_of_what_is_written_back_is_seen_whole() -> None:
    """A hole of max_hole_cells view cells that starts where the written box ends: its far
    end, and the wall that closes the gap beyond it, must lie inside the window, or it would
    look open to the unseen beyond or larger than it is."""
    log_odds = np.full((200, 240), MISS)
    log_odds[100:104, 120:156] = 0.0  # view cells 30..38 of row 25: a hole
    log_odds[100:104, 156:160] = 0.0  # view cell 39, next to a wall: closed, not hole
    log_odds[100:104, 160:164] = 2 * HIT
    views = IncrementalView()
    assert checked(views, occupancy(log_odds)).classes[25, 30] == FREE
    log_odds[101, 81] = HIT  # view cell (25, 20): ten cells from the hole's near end
    assert checked(views, occupancy(log_odds)).classes[25, 30] == FREE
    assert views.stats.kind == "window"


def test_edits_far_apart_are_computed_on_windows_of_their_own() -> None:
    log_odds = np.full((400, 400), MISS)
    views = IncrementalView()
    checked(views, occupancy(log_odds))
    log_odds[20:24, 10:60] = 2 * HIT  # a wall in one corner...
    log_odds[370:400, 380:384] = 2 * HIT  # ...and one in the opposite corner, in one scan
    checked(views, occupancy(log_odds))
    assert views.stats.kind == "window"
    assert views.stats.distance_cells < 0.3 * log_odds.size


def test_a_grown_map_is_placed_in_its_new_frame() -> None:
    rng = np.random.default_rng(3)
    log_odds = np.zeros((96, 128))
    origin = (0.0, 0.0)
    for _ in range(20):
        random_edit(log_odds, rng)
    views = IncrementalView()
    checked(views, occupancy(log_odds, origin))
    kinds = []
    # Grown by tiles of 32 cells on every side in turn, edits in the new part and the old.
    for left, below, right, above in [(32, 0, 0, 0), (0, 32, 0, 0), (0, 0, 32, 0), (0, 0, 0, 32)]:
        rows, cols = log_odds.shape
        grown = np.zeros((rows + below + above, cols + left + right))
        grown[above : above + rows, left : left + cols] = log_odds
        log_odds, origin = grown, (origin[0] - left * RES, origin[1] - below * RES)
        for _ in range(3):
            random_edit(log_odds, rng)
        checked(views, occupancy(log_odds, origin))
        kinds.append(views.stats.kind)
        random_edit(log_odds, rng)
        checked(views, occupancy(log_odds, origin))
    assert kinds == ["grown"] * 4


def test_a_hole_at_an_old_edge_is_filled_once_the_map_grew_around_it() -> None:
    log_odds = np.full((64, 64), MISS)
    log_odds[20:28, 0:8] = 0.0  # unseen, touching the left edge: the world beyond, no hole
    views = IncrementalView()
    assert checked(views, occupancy(log_odds)).classes[5, 0] == UNKNOWN
    grown = np.full((64, 96), MISS)  # grown by 32 cells to the left, all seen free
    grown[:, 32:] = log_odds
    view = checked(views, occupancy(grown, (-0.32, 0.0)))
    assert views.stats.kind == "grown"
    assert view.classes[5, 8] == FREE  # enclosed now


def test_a_map_shifted_by_less_than_a_block_is_rebuilt() -> None:
    log_odds = np.full((64, 64), MISS)
    log_odds[30, 10:50] = 2 * HIT
    views = IncrementalView()
    checked(views, occupancy(log_odds))
    grown = np.zeros((64, 66))
    grown[:, 2:] = log_odds
    checked(views, occupancy(grown, (-0.02, 0.0)))
    assert views.stats.kind == "full"


def test_an_unchanged_map_gives_the_same_view_and_earlier_views_stay_as_they_were() -> None:
    log_odds = np.full((120, 120), MISS)
    views = IncrementalView()
    first = checked(views, occupancy(log_odds))
    assert checked(views, occupancy(log_odds)) is first
    assert views.stats.kind == "unchanged"
    kept = {name: getattr(first, name).copy() for name in ARRAYS}
    log_odds[60, 20:100] = 2 * HIT
    second = checked(views, occupancy(log_odds))
    assert views.stats.kind == "window"
    for name in ARRAYS:
        assert np.array_equal(getattr(first, name), kept[name])
    assert not np.array_equal(second.classes, first.classes)


def test_other_settings_rebuild_the_view() -> None:
    log_odds = np.full((120, 120), MISS)
    log_odds[60, 20:100] = 2 * HIT
    views = IncrementalView()
    checked(views, occupancy(log_odds))
    checked(views, occupancy(log_odds), max_wall_distance_m=0.3)
    assert views.stats.kind == "full"
    checked(views, occupancy(log_odds), max_wall_distance_m=0.3, cell_m=0.03)
    assert views.stats.kind == "full"
    with pytest.raises(ValueError, match="max_wall_distance_m"):
        views.view(occupancy(log_odds), max_wall_distance_m=math.inf)


def test_the_cap_is_beyond_what_the_planner_reads() -> None:
    inflation_m = 0.07 + 0.01
    assert planner_reach_m(inflation_m) > inflation_m + 0.15  # the planner's wall cost range
    assert planner_reach_m(inflation_m, 0.3) > inflation_m + 0.3  # its shortcut clearance


def assert_same_decisions(capped: CellGrid, full: CellGrid, rng: np.random.Generator) -> None:
    """The explorer's planner decides the same on both views: the cells it may stand on,
    their costs, which straight moves are clear, the wavefront and the paths it gives."""
    settings = ExplorerSettings()
    planners = [
        GridPlanner(
            view,
            robot_radius_m=settings.robot_radius_m,
            margin_m=settings.margin_m,
            shortcut_margin_m=settings.shortcut_margin_m,
        )
        for view in (capped, full)
    ]
    assert np.array_equal(planners[0].traversable, planners[1].traversable)
    assert np.array_equal(planners[0].cell_cost, planners[1].cell_cost)
    cells = np.argwhere(planners[0].traversable)
    if len(cells) < 2:
        return
    picks = cells[rng.integers(0, len(cells), size=(60, 2))]
    for a, b in picks:
        a_m, b_m = capped.centres_m(a[:1], a[1:])[0], capped.centres_m(b[:1], b[1:])[0]
        assert planners[0].segment_is_clear(a_m, b_m) == planners[1].segment_is_clear(a_m, b_m)
    start = capped.centre_m(*cells[rng.integers(0, len(cells))])
    waves = [planner.wavefront(start) for planner in planners]
    assert waves[0] is not None and waves[1] is not None
    assert np.array_equal(waves[0].cost, waves[1].cost)
    reached = np.argwhere(waves[0].reachable)
    for row, col in reached[rng.integers(0, len(reached), size=5)]:
        goal = capped.centre_m(row, col)
        paths = [wave.path_to(goal) for wave in waves]
        assert paths[0] is not None and paths[1] is not None
        assert np.array_equal(paths[0].waypoints_m, paths[1].waypoints_m)


def test_the_capped_view_gives_the_planner_the_same_decisions() -> None:
    rng = np.random.default_rng(4)
    log_odds = np.full((240, 300), MISS)  # a room seen free, walls in it, gaps between rays
    for _ in range(40):
        random_edit(log_odds, rng)
    grid = occupancy(log_odds)
    capped, full = exploration_view(grid, max_wall_distance_m=CAP_M), exploration_view(grid)
    assert capped.fine_wall_distance_m is not None and full.fine_wall_distance_m is not None
    far = full.fine_wall_distance_m >= CAP_M
    assert far.any() and np.isinf(capped.fine_wall_distance_m[far]).all()
    assert np.array_equal(capped.fine_wall_distance_m[~far], full.fine_wall_distance_m[~far])
    assert_same_decisions(capped, full, rng)


def test_the_view_equals_the_full_one_at_every_scan_of_an_exploration() -> None:
    """The explorer on a bundled world with SLAM in the loop: the live map grows, the best
    particle changes, scans add rays; every scan's view is checked, and every 20th scan's
    planner decisions against the uncapped view."""
    world = load_world(BUNDLED_WORLDS_DIR / "labyrinth.yaml")
    link = open_sim_link(world, seed=0)
    engine = SlamEngine(link.sensor, SlamSettings.for_sensor(link.sensor), start_pose=world.start)
    explorer = FrontierExplorer(ExplorerSettings(robot_radius_m=link.robot.radius_m))
    kinds: list[str] = []
    rng = np.random.default_rng(0)

    class Checked(IncrementalView):
        def view(self, grid: OccupancyGrid, **settings: Any) -> CellGrid:
            got = super().view(grid, **settings)
            assert_same_view(got, exploration_view(grid, **settings))
            kinds.append(self.stats.kind)
            if len(kinds) % 20 == 0:
                settings.pop("max_wall_distance_m")
                assert_same_decisions(got, exploration_view(grid, **settings), rng)
            return got

    explorer._views = Checked()
    scans = run_policy(link, FrontierPolicy(explorer), 300, engine=engine)
    assert scans > 200 and len(kinds) > 200
    assert kinds.count("window") > 0.6 * len(kinds) and "grown" in kinds
