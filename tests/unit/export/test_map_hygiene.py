"""Map hygiene: lone occupied dots and free rays beyond the walls leave the exported map; walls,
corners, corridors and the room's free space stay (backend/export/map_hygiene.py)."""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from backend.bench.slam_accuracy import record_sim_run, run_engine
from backend.export.map_files import (
    PGM_UNKNOWN,
    export_bytes,
    grid_from_matrix,
    map_pgm_bytes,
    map_quadtree_bytes,
)
from backend.export.map_hygiene import (
    CONFIRMED_FACTOR,
    clean_classes,
    clean_grid,
    free_rays,
    lone_occupied,
    reach_cells,
)
from backend.sim.world import BUNDLED_WORLDS_DIR
from backend.slam.grid_map import OccupancyGrid
from backend.slam.settings import SlamSettings

OCC, FREE, UNK = 1, 0, -1
RES = 0.01  # 1 cm cells: the rules reach 5 cells


def room(size: int = 80, lo: int = 20, hi: int = 60) -> np.ndarray:
    """Classes of a square room at 1 cm: walls on rows/cols ``lo`` and ``hi``, free inside,
    unknown outside."""
    classes = np.full((size, size), UNK, dtype=np.int8)
    classes[lo : hi + 1, lo : hi + 1] = OCC
    classes[lo + 1 : hi, lo + 1 : hi] = FREE
    return classes


def removed(classes: np.ndarray, resolution_m: float = RES) -> np.ndarray:
    cleaned, cleaning = clean_classes(classes, resolution_m)
    assert np.array_equal(cleaned == UNK, (classes == UNK) | cleaning.removed)
    assert np.array_equal(cleaned[~cleaning.removed], classes[~cleaning.removed])
    return cleaning.removed


def test_the_rules_reach_five_centimetres_and_at_least_one_cell() -> None:
    assert [reach_cells(r) for r in (0.005, 0.01, 0.02, 0.05, 0.1)] == [10, 5, 2, 1, 1]


def test_a_clean_room_loses_nothing() -> None:
    """Walls, corners and every free cell inside the room stay."""
    assert not removed(room()).any()


@pytest.mark.parametrize("resolution_m", [0.01, 0.05])
def test_a_lone_occupied_dot_in_the_room_is_removed(resolution_m: float) -> None:
    classes = room()
    classes[40, 40] = OCC
    gone = removed(classes, resolution_m)
    assert gone[40, 40] and gone.sum() == 1
    assert clean_classes(classes, resolution_m)[0][40, 40] == UNK


def test_a_lone_dot_in_unknown_space_is_removed_too() -> None:
    classes = room()
    classes[5, 70] = OCC
    assert removed(classes)[5, 70]


def test_a_lone_pair_is_removed_but_three_in_a_row_stay() -> None:
    pair = room()
    pair[40, 40:42] = OCC
    assert removed(pair).sum() == 2
    three = room()
    three[40, 39:42] = OCC  # the smallest wall that stays on its own
    assert not removed(three).any()


def test_a_dot_within_five_centimetres_of_a_wall_stays_and_one_farther_goes() -> None:
    near, far = room(), room()
    near[25, 40] = OCC  # 5 cells below the wall on row 20
    far[26, 40] = OCC
    assert not removed(near).any()
    assert removed(far)[26, 40]


def test_at_five_centimetres_the_rule_is_the_eight_neighbourhood() -> None:
    classes = room()
    classes[40, 40] = classes[41, 41] = OCC  # diagonal neighbours: one group
    classes[40, 45] = classes[40, 47] = OCC  # two cells apart: each alone at 5 cm cells
    gone = removed(classes, 0.05)
    assert gone[40, 45] and gone[40, 47]
    assert gone[40, 40] and gone[41, 41]  # a pair alone, 8-connected
    classes[42, 42] = OCC  # a third: three in a diagonal stay
    assert not removed(classes, 0.05)[40:43, 40:43].any()


def test_a_dotted_wall_stays() -> None:
    """The simulated IR's walls at 1 cm: hits a few cells apart, none touching another."""
    classes = np.full((60, 80), UNK, dtype=np.int8)
    classes[21:50, 10:70] = FREE
    classes[20, 10:70:4] = OCC  # a hit every 4 cm
    assert not removed(classes).any()
    # The plain 8-neighbour rule (what 5 cm cells give) would take every one of them.
    assert removed(classes, 0.05)[20].sum() == 15


def test_a_corner_stays() -> None:
    classes = np.full((60, 60), UNK, dtype=np.int8)
    classes[21:50, 21:50] = FREE
    classes[20, 20:50] = OCC
    classes[20:50, 20] = OCC
    assert not removed(classes).any()
    little = np.full((20, 20), UNK, dtype=np.int8)
    little[10, 10:12] = OCC
    little[11, 10] = OCC  # an L of three cells
    assert not removed(little).any()


def test_a_single_free_ray_beyond_a_wall_is_removed_up_to_the_wall() -> None:
    classes = room()
    classes[2:21, 40] = FREE  # through a gap in the top wall, 18 cells out into unknown
    gone = removed(classes)
    ray = np.zeros_like(gone)
    ray[2:21, 40] = True
    assert np.array_equal(gone, ray)  # the whole ray, the gap cell too; the room untouched


def test_a_slanted_ray_beyond_a_wall_is_removed() -> None:
    """A beam at 45 degrees crosses the grid as a staircase: no 2 x 2 block of free cells."""
    classes = room()
    ray = [(20, 30)]  # the gap in the top wall
    for step in range(12):
        ray += [(19 - step, 30 - step), (19 - step, 29 - step)]
    for cell in ray:
        classes[cell] = FREE
    expected = np.zeros(classes.shape, dtype=bool)
    expected[tuple(np.array(ray).T)] = True
    assert np.array_equal(removed(classes), expected)


def test_a_corridor_two_cells_wide_stays() -> None:
    classes = room()
    classes[2:21, 40:42] = FREE  # a doorway two cells wide and the corridor beyond
    assert not removed(classes).any()


def test_a_ray_into_unexplored_space_that_no_wall_cuts_off_stays() -> None:
    classes = room()
    classes[20, 21:60] = FREE  # the top of the room is open: not seen yet, no wall there
    classes[2:20, 40] = FREE  # one beam reaching out of it
    assert not removed(classes).any()


def test_cleaning_twice_changes_nothing() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        classes = room()
        classes[rng.integers(0, 80, 30), rng.integers(0, 80, 30)] = OCC
        for col in rng.integers(22, 58, 4):
            classes[rng.integers(0, 10) : 21, col] = FREE
        once, first = clean_classes(classes, RES)
        assert first.removed.any()
        twice, second = clean_classes(once, RES)
        assert np.array_equal(once, twice) and not second.removed.any()


def grid_of(classes: np.ndarray) -> OccupancyGrid:
    log_odds = np.select([classes == OCC, classes == FREE], [2.0, -1.0], 0.0).astype(np.float32)
    return OccupancyGrid(log_odds, (0.0, 0.0), RES, 1.2, -0.35)


def test_a_lone_dot_hit_often_enough_stays() -> None:
    """A chair leg seen from many poses is a lone dot too; its evidence keeps it."""
    classes = room()
    classes[40, 40] = classes[30, 30] = OCC
    grid = grid_of(classes)  # occupied cells at log-odds 2.0, the threshold 1.2
    strong = grid.log_odds.copy()
    strong[30, 30] = CONFIRMED_FACTOR * grid.occupied_log_odds
    cleaned, cleaning = clean_grid(replace(grid, log_odds=strong))
    assert cleaning.lone_occupied[40, 40] and not cleaning.lone_occupied[30, 30]
    assert cleaned.classes()[30, 30] == OCC and cleaned.classes()[40, 40] == UNK


def test_the_map_files_are_written_from_the_cleaned_grid() -> None:
    classes = room()
    classes[40, 40] = classes[30, 30] = OCC
    classes[2:21, 40] = FREE
    grid = grid_of(classes)
    grid.log_odds[30, 30] = 5.0  # confirmed: it stays, and stays when rebuilt from map.npy
    cleaned, cleaning = clean_grid(grid)
    assert cleaning.counts() == {"lone_occupied": 1, "free_rays": 19}
    assert np.all(cleaned.log_odds[cleaning.removed] == 0.0)
    assert np.array_equal(cleaned.log_odds[~cleaning.removed], grid.log_odds[~cleaning.removed])
    files = export_bytes(grid)
    assert files["map.pgm"] == map_pgm_bytes(grid) == map_pgm_bytes(cleaned)
    matrix = np.load(io.BytesIO(files["map.npy"]))
    assert matrix[40, 40] == -1 and (matrix[2:21, 40] == -1).all() and matrix[30, 30] == 100
    # A crashed session's tree, rebuilt from map.npy, is the tree of the files.
    rebuilt = grid_from_matrix(matrix, (0.0, 0.0), RES)
    assert map_quadtree_bytes(rebuilt) == files["map_quadtree.pickle"]
    assert clean_grid(cleaned)[0] is cleaned  # nothing left to remove: the same grid back


def test_the_png_shows_removed_cells_as_unknown() -> None:
    classes = room()
    classes[40, 40] = OCC
    pixels = np.asarray(Image.open(io.BytesIO(export_bytes(grid_of(classes))["map.png"])))
    assert pixels[40, 40] == PGM_UNKNOWN and pixels[40, 39] > 150 and pixels[20, 40] < 50


def test_a_simulated_run_exports_no_lone_occupied_cell_and_no_cut_off_ray() -> None:
    """The office world, 300 wall-following scans: its SLAM map has both kinds of litter,
    its export neither (but for lone dots confirmed by many hits), and the filter takes a
    sliver of the known cells."""
    sensor, observations, _ = record_sim_run(BUNDLED_WORLDS_DIR / "office.yaml", 300, 1)
    settings = replace(SlamSettings.for_sensor(sensor), seed=1, particles=30)
    engine = run_engine(sensor, settings, observations).engine
    assert engine is not None
    grid = engine.best_map()
    k = reach_cells(grid.resolution_m)
    raw = grid.classes()
    confirmed = grid.log_odds >= CONFIRMED_FACTOR * grid.occupied_log_odds
    assert lone_occupied(raw == OCC, k, confirmed).any()
    assert free_rays(raw == FREE, raw == OCC, k).any()
    matrix = np.load(io.BytesIO(export_bytes(grid)["map.npy"]))
    exported = np.select([matrix == 100, matrix == 0], [OCC, FREE], UNK)
    assert not lone_occupied(exported == OCC, k, confirmed).any()
    assert not free_rays(exported == FREE, exported == OCC, k).any()
    changed = exported != raw
    assert (exported[changed] == UNK).all()  # only ever made unknown
    assert changed.sum() < 0.01 * (raw != UNK).sum()
    assert (exported == OCC).sum() > 0.97 * (raw == OCC).sum()  # the walls stay


def test_export_bytes_without_the_tree_cleans_once_and_gives_the_same_files() -> None:
    """What a running session's snapshots could use instead of cleaning per file."""
    classes = room()
    classes[40, 40] = OCC
    grid = grid_of(classes)
    every = export_bytes(grid)
    fast = export_bytes(grid, with_quadtree=False)
    assert list(fast) == [name for name in every if name != "map_quadtree.pickle"]
    assert all(fast[name] == every[name] for name in fast)
