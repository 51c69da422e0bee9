import numpy as np
import pytest

from backend.explore.grid_view import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    CellGrid,
    block_evidence,
    block_wall_distances_m,
    exploration_view,
    fine_blocks,
    map_classes,
    small_enclosed_holes,
    well_seen,
)
from backend.slam.grid_map import OccupancyGrid

HIT = 0.85  # one hit, below the occupied threshold of 1.2
MISS = -0.4  # one free pass, below the free threshold of -0.35


def occupancy(log_odds: np.ndarray, origin_xy_m: tuple[float, float] = (0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(
        log_odds=log_odds.astype(np.float32),
        origin_xy_m=origin_xy_m,
        resolution_m=0.01,
        occupied_log_odds=1.2,
        free_log_odds=-0.35,
    )


def test_cell_grid_places_cells_like_the_occupancy_grid() -> None:
    grid = CellGrid(np.zeros((4, 5), dtype=np.int8), origin_xy_m=(-1.0, 2.0), resolution_m=0.1)
    assert grid.cell_of(-0.95, 2.05) == (3, 0)  # lower-left cell is the last row
    assert grid.cell_of(-0.55, 2.35) == (0, 4)
    assert grid.centre_m(3, 0) == (-0.95, 2.05)
    assert not grid.contains(*grid.cell_of(-1.05, 2.05))


def test_coarse_cells_are_walls_free_or_unknown_by_their_fine_cells() -> None:
    log_odds = np.zeros((8, 12))
    log_odds[4:8, 0:4] = MISS  # lower-left block seen free
    log_odds[4:8, 4:8] = MISS
    log_odds[5, 5] = 2 * HIT  # one occupied cell makes its block a wall
    log_odds[0, 8] = HIT  # a single hit is an IR outlier, not a wall...
    log_odds[4:8, 8:12] = MISS
    log_odds[5, 9] = log_odds[6, 10] = HIT  # ...two single hits in one block are a wall
    log_odds[0:4, 0:2] = MISS  # a block with half of its cells seen free
    view = exploration_view(occupancy(log_odds), cell_m=0.04, wall_close_cells=0, max_hole_cells=0)
    assert view.resolution_m == 0.04
    assert view.classes.tolist() == [[FREE, UNKNOWN, UNKNOWN], [FREE, OCCUPIED, OCCUPIED]]
    assert view.free_share is not None
    assert view.free_share[0, 0] == 0.5 and view.free_share[1, 0] == 1.0


def test_the_view_keeps_the_lower_left_corner_when_the_map_is_not_a_multiple_of_the_cell() -> None:
    log_odds = np.full((10, 10), MISS)
    log_odds[9, 0] = 2 * HIT  # the lower-left fine cell
    view = exploration_view(occupancy(log_odds, (0.32, -0.64)), cell_m=0.04, wall_close_cells=0)
    assert view.shape == (3, 3)
    assert view.origin_xy_m == (0.32, -0.64)
    assert view.classes[2, 0] == OCCUPIED
    assert view.cell_of(0.33, -0.63) == (2, 0)


def test_gaps_between_wall_hits_are_closed_but_free_cells_stay_free() -> None:
    classes = np.full((5, 7), UNKNOWN, dtype=np.int8)
    classes[3:, :] = FREE
    classes[2, [0, 2, 4, 6]] = OCCUPIED  # a wall seen from afar: hits with gaps between
    classes[2, 5] = FREE  # a ray went through here: keep it open
    log_odds = np.kron(
        np.where(classes == OCCUPIED, 2 * HIT, np.where(classes == FREE, MISS, 0)), np.ones((4, 4))
    )
    view = exploration_view(occupancy(log_odds), cell_m=0.04, wall_close_cells=1, max_hole_cells=0)
    assert view.classes[2].tolist() == [OCCUPIED] * 5 + [FREE, OCCUPIED]


def test_small_holes_inside_known_space_are_filled_open_space_is_not() -> None:
    unknown = np.zeros((8, 8), dtype=bool)
    unknown[2, 2] = unknown[2, 3] = True  # a gap between rays
    unknown[4:7, 4:7] = True  # nine cells
    unknown[0, 6:] = True  # touches the border: the unseen world beyond
    assert np.argwhere(small_enclosed_holes(unknown, 2)).tolist() == [[2, 2], [2, 3]]
    assert small_enclosed_holes(unknown, 9).sum() == 11


def test_well_seen_marks_sparsely_seen_free_cells_unknown() -> None:
    classes = np.array([[FREE, FREE, OCCUPIED, UNKNOWN]], dtype=np.int8)
    share = np.array([[0.3, 0.8, 0.0, 0.0]])
    view = CellGrid(classes, (0.0, 0.0), 0.04, share)
    assert well_seen(view, 0.5).classes.tolist() == [[UNKNOWN, FREE, OCCUPIED, UNKNOWN]]
    assert well_seen(view, 0.0) is view


def test_wall_distances_come_from_the_fine_map_not_from_whole_coarse_cells() -> None:
    log_odds = np.full((8, 16), MISS)
    log_odds[:, 1] = 2 * HIT  # a wall along fine column 1, inside coarse column 0
    view = exploration_view(occupancy(log_odds), cell_m=0.04, wall_close_cells=0)
    assert view.classes[0].tolist() == [OCCUPIED, FREE, FREE, FREE]
    assert view.wall_distance_m is not None
    diagonal_m = np.sqrt(2.0) * 0.01  # any point of a fine cell is within half of it twice over
    # Coarse column 2 starts at fine column 8: 7 cells from the wall's centre line.
    assert view.wall_distance_m[0, 2] == pytest.approx(0.07 - diagonal_m)
    assert view.wall_distance_m[0, 1] == pytest.approx(0.03 - diagonal_m)
    # Whole coarse cells would have put the wall much closer: two cells less their diagonal.
    assert view.wall_distance_m[0, 2] > 0.08 - np.sqrt(2.0) * 0.04 + 0.03


def test_map_classes_are_the_grids_own() -> None:
    rng = np.random.default_rng(0)
    log_odds = rng.choice([-2.0, -0.35, -0.2, 0.0, 0.85, 1.2, 3.0, np.nan], size=(30, 40))
    grid = occupancy(log_odds)
    assert np.array_equal(map_classes(grid), grid.classes())
    odd = OccupancyGrid(grid.log_odds, (0.0, 0.0), 0.01, occupied_log_odds=-1.0, free_log_odds=1.0)
    assert np.array_equal(map_classes(odd), odd.classes())  # thresholds the other way round


@pytest.mark.parametrize("factor", [1, 2, 3, 4, 5])
def test_block_reductions_are_those_over_each_block(factor: int) -> None:
    rng = np.random.default_rng(factor)
    classes = rng.choice(
        np.array([FREE, OCCUPIED, UNKNOWN], dtype=np.int8), size=(7 * factor, 9 * factor)
    )
    hits = rng.random(classes.shape) < 0.1
    classes_blocks, hits_blocks = fine_blocks(classes, hits, factor)
    wall, free_share = block_evidence(classes_blocks, hits_blocks)
    assert np.array_equal(
        wall, (classes_blocks == OCCUPIED).any(axis=(1, 3)) | (hits_blocks.sum(axis=(1, 3)) >= 2)
    )
    assert np.array_equal(free_share, (classes_blocks == FREE).mean(axis=(1, 3)))
    distance_m = rng.random(classes.shape)
    least, centre = block_wall_distances_m(distance_m, factor)
    by_block = distance_m.reshape(7, factor, 9, factor)
    middle = slice((factor - 1) // 2, factor // 2 + 1)
    assert np.array_equal(least, by_block.min(axis=(1, 3)))
    assert np.array_equal(centre, by_block[:, middle, :, middle].max(axis=(1, 3)))


def test_capped_wall_distances_read_inf_from_the_cap_on() -> None:
    log_odds = np.full((8, 40), MISS)
    log_odds[:, 1] = 2 * HIT
    grid = occupancy(log_odds)
    full, capped = exploration_view(grid), exploration_view(grid, max_wall_distance_m=0.2)
    assert full.fine_wall_distance_m is not None and capped.fine_wall_distance_m is not None
    near = full.fine_wall_distance_m < 0.2
    assert near.any() and not near.all()
    assert np.array_equal(capped.fine_wall_distance_m[near], full.fine_wall_distance_m[near])
    assert np.isinf(capped.fine_wall_distance_m[~near]).all()
    assert np.array_equal(capped.classes, full.classes)
