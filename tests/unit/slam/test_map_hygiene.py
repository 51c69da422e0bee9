"""The map hygiene's rules in numpy (backend/slam/map_hygiene.py) against a reference written
with scipy.ndimage: what the exports did before the rules moved to the SLAM package (which
imports numpy only), and what the rules say in the plainest terms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from backend.slam.map_hygiene import (
    LONE_MAX_CELLS,
    components,
    dilate,
    free_rays,
    lone_occupied,
    near_wall,
    neighbour_pairs,
    square_counts,
    thick_free,
)

EIGHT = np.ones((3, 3), dtype=bool)


def reference_lone(occupied: np.ndarray, k: int, confirmed: np.ndarray | None) -> np.ndarray:
    labels, count = ndimage.label(occupied, structure=EIGHT)
    if count == 0:
        return np.zeros_like(occupied)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    counts = ndimage.uniform_filter(occupied.astype(float), 2 * k + 1, mode="constant")
    counts = np.rint(counts * (2 * k + 1) ** 2).astype(int)
    crowded = occupied & (counts != sizes[labels])
    has_company = np.bincount(labels[crowded], minlength=count + 1) > 0
    lone = (sizes <= LONE_MAX_CELLS) & ~has_company
    if confirmed is not None:
        lone &= np.bincount(labels[occupied & confirmed], minlength=count + 1) == 0
    lone[0] = False
    return lone[labels]


def reference_rays(free: np.ndarray, occupied: np.ndarray, k: int) -> np.ndarray:
    near = ndimage.maximum_filter(occupied, size=2 * k + 1, mode="constant", cval=False)
    thick = thick_free(free)
    clear = free & ~near
    pieces, count = ndimage.label(clear, structure=EIGHT)
    if count == 0:
        return np.zeros_like(free)
    has_thick = np.bincount(pieces[clear & thick], minlength=count + 1) > 0
    has_thick[0] = True
    cut = clear & ~has_thick[pieces]
    thin = free & ~thick
    rays, ray_count = ndimage.label(thin, structure=EIGHT)
    reaching = np.zeros(ray_count + 1, dtype=bool)
    reaching[rays[cut]] = True
    reaching[0] = False
    return cut | (reaching[rays] & near)


def random_classes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int]:
    h, w = rng.integers(2, 50, 2)
    p_occupied = rng.uniform(0, 0.2)
    p_free = rng.uniform(0.3, 0.95 - p_occupied)
    classes = rng.choice(
        np.array([1, 0, -1], np.int8), size=(h, w), p=[p_occupied, p_free, 1 - p_occupied - p_free]
    )
    return classes == 1, classes == 0, int(rng.integers(1, 7))


@pytest.mark.parametrize("seed", range(4))
def test_the_rules_are_the_scipy_reference_on_random_grids(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for trial in range(400):
        occupied, free, k = random_classes(rng)
        confirmed = rng.random(occupied.shape) < 0.1 if trial % 2 else None
        lone = lone_occupied(occupied, k, confirmed)
        np.testing.assert_array_equal(lone, reference_lone(occupied, k, confirmed))
        walls = occupied & ~lone
        np.testing.assert_array_equal(
            free_rays(free, walls, k), reference_rays(free, walls, k), err_msg=str(trial)
        )


def test_square_counts_and_dilate_are_the_scipy_filters() -> None:
    rng = np.random.default_rng(5)
    for _ in range(300):
        mask = rng.random(tuple(rng.integers(1, 60, 2))) < rng.uniform(0, 0.5)
        k = int(rng.integers(1, 12))
        box = ndimage.uniform_filter(mask.astype(float), 2 * k + 1, mode="constant")
        np.testing.assert_array_equal(
            square_counts(mask, k), np.rint(box * (2 * k + 1) ** 2).astype(int)
        )
        np.testing.assert_array_equal(
            dilate(mask, k), ndimage.maximum_filter(mask, size=2 * k + 1, mode="constant")
        )
        lone = lone_occupied(mask, k)
        np.testing.assert_array_equal(
            near_wall(mask, lone, k, square_counts(mask, k)), dilate(mask & ~lone, k)
        )


def test_components_are_scipys_labels() -> None:
    rng = np.random.default_rng(6)
    for _ in range(200):
        mask = rng.random(tuple(rng.integers(1, 40, 2))) < rng.uniform(0.05, 0.7)
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            continue
        a, b = neighbour_pairs(rows, cols)
        roots = components(rows.size, a, b)
        labels, _ = ndimage.label(mask, structure=EIGHT)
        # The same partition: one root per label, one label per root.
        pairs = set(zip(roots.tolist(), labels[rows, cols].tolist(), strict=True))
        assert len(pairs) == len(set(roots.tolist())) == len(set(labels[rows, cols].tolist()))
        assert (roots <= np.arange(rows.size)).all()  # each node's root is its smallest


def test_a_ray_longer_than_the_bound_stays() -> None:
    """A ray through a gap, rows 19 to 59: its piece beyond the wall zone spans rows 19 to 53
    (35 cells), its thin group with the stretch through the zone 41 cells."""
    free = np.zeros((100, 30), dtype=bool)
    occupied = np.zeros_like(free)
    free[60:, :] = True  # a room ...
    occupied[59, :] = True  # ... below a wall ...
    occupied[59, 15] = False
    free[19:60, 15] = True  # ... and a ray through a gap in it
    ray = np.zeros_like(free)
    ray[19:60, 15] = True
    piece = np.zeros_like(free)
    piece[19:54, 15] = True
    np.testing.assert_array_equal(free_rays(free, occupied, 5), ray)
    np.testing.assert_array_equal(free_rays(free, occupied, 5, max_extent=41), ray)
    np.testing.assert_array_equal(free_rays(free, occupied, 5, max_extent=40), piece)
    np.testing.assert_array_equal(free_rays(free, occupied, 5, max_extent=35), piece)
    assert not free_rays(free, occupied, 5, max_extent=34).any()
