"""Ray casting against distances worked out by hand, and against a slow exact reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim.raycast import RayCaster, cast_rays
from backend.sim.world import World
from backend.slam.pose import Pose

RES_M = 0.01


def make_world(occupied: np.ndarray, resolution_m: float = RES_M, origin=(0.0, 0.0)) -> World:
    return World(
        occupied=occupied, resolution_m=resolution_m, origin=origin, start=Pose(0.0, 0.0, 0.0)
    )


def open_room(rows: int = 200, cols: int = 200) -> np.ndarray:
    """Free space with no walls inside the image: the border outside it is the only wall."""
    return np.zeros((rows, cols), dtype=bool)


def set_cell(occupied: np.ndarray, col: int, row_up: int) -> None:
    """Mark the cell at column ``col``, row ``row_up`` counted from the bottom, as wall."""
    occupied[occupied.shape[0] - 1 - row_up, col] = True


def test_beam_at_known_wall_distance() -> None:
    occupied = open_room()
    occupied[:, 100] = True  # the wall's first cell starts at x = 1.00 m
    world = make_world(occupied)
    ranges = cast_rays(world, 0.505, 0.5, np.array([0.0]), 2.0)
    assert ranges[0] == pytest.approx(0.495, abs=1e-9)


def test_beam_backwards_hits_the_image_border() -> None:
    world = make_world(open_room())
    ranges = cast_rays(world, 0.505, 0.5, np.array([math.pi, math.pi / 2, -math.pi / 2]), 5.0)
    np.testing.assert_allclose(ranges, [0.505, 1.5, 0.5], atol=1e-9)


def test_origin_offset_is_respected() -> None:
    occupied = open_room()
    occupied[:, 100] = True  # wall starts at x = -2 + 1.00 = -1.00 m
    world = make_world(occupied, origin=(-2.0, 3.0))
    ranges = cast_rays(world, -1.3, 3.5, np.array([0.0]), 2.0)
    assert ranges[0] == pytest.approx(0.3, abs=1e-9)


def test_diagonal_beam_into_a_corner() -> None:
    occupied = open_room()
    occupied[:, 100] = True  # vertical wall from x = 1.00
    occupied[:100, :] = True  # horizontal wall from y = 1.00 (top half of the image)
    world = make_world(occupied)
    # From (0.5, 0.5) at 45 degrees the ray meets the corner (1.0, 1.0) exactly.
    ranges = cast_rays(world, 0.5, 0.5, np.array([math.pi / 4]), 2.0)
    assert ranges[0] == pytest.approx(0.5 * math.sqrt(2.0), abs=1e-9)
    # Slightly steeper: it meets the horizontal wall first, at y = 1.0.
    angle = math.atan2(0.5, 0.4)
    ranges = cast_rays(world, 0.5, 0.5, np.array([angle]), 2.0)
    assert ranges[0] == pytest.approx(math.hypot(0.4, 0.5), abs=1e-9)


def test_ray_cannot_slip_between_diagonal_wall_cells() -> None:
    occupied = open_room(20, 20)
    set_cell(occupied, 10, 9)  # two cells touching only at the corner (10, 10) in cell units
    set_cell(occupied, 9, 10)
    world = make_world(occupied)
    ranges = cast_rays(world, 0.055, 0.055, np.array([math.pi / 4]), 1.0)
    assert ranges[0] == pytest.approx(math.hypot(0.045, 0.045), abs=1e-9)


def test_ray_through_a_wall_cell_corner_hits_it() -> None:
    occupied = open_room(20, 20)
    set_cell(occupied, 10, 10)  # a lone wall cell; the 45 degree ray meets its corner (10, 10)
    world = make_world(occupied)
    # Up-right into its lower-left corner, and down-left into its upper-right corner (0.11, 0.11).
    for start_m, angle, leg_m in ((0.055, math.pi / 4, 0.045), (0.145, -3 * math.pi / 4, 0.035)):
        ranges = cast_rays(world, start_m, start_m, np.array([angle]), 1.0)
        assert ranges[0] == pytest.approx(math.hypot(leg_m, leg_m), abs=1e-9)


def test_beam_through_a_doorway_reaches_the_wall_behind() -> None:
    occupied = open_room(200, 300)
    occupied[:, 100] = True  # a wall at x = 1.00 .. 1.01 ...
    occupied[95:105, 100] = False  # ... with a 10 cm doorway for y in [0.95, 1.05)
    occupied[:, 250] = True  # and the wall behind it, from x = 2.50
    world = make_world(occupied)
    angles = np.array([0.0, 0.0])
    through = cast_rays(world, 0.5, 1.0, angles[:1], 3.0)
    blocked = cast_rays(world, 0.5, 0.9, angles[1:], 3.0)
    assert through[0] == pytest.approx(2.0, abs=1e-9)
    assert blocked[0] == pytest.approx(0.5, abs=1e-9)


def test_ray_along_a_wall_edge_touches_it() -> None:
    occupied = open_room()
    occupied[100:, 150] = True  # a post whose top edge is the line y = 1.00
    world = make_world(occupied)
    ranges = cast_rays(world, 0.3, 1.0, np.array([0.0]), 3.0)
    assert ranges[0] == pytest.approx(1.2, abs=1e-9)


def test_max_range_gives_no_hit() -> None:
    occupied = open_room()
    occupied[:, 100] = True
    world = make_world(occupied)
    ranges = cast_rays(world, 0.505, 0.5, np.array([0.0, 0.0]), 0.4)
    assert np.all(np.isinf(ranges))
    exactly = cast_rays(world, 0.5, 0.5, np.array([0.0]), 0.5)
    assert exactly[0] == pytest.approx(0.5, abs=1e-9)  # a wall at exactly max range counts


def test_ray_next_to_the_image_border_hits_the_border() -> None:
    world = make_world(open_room(50, 50))
    ranges = cast_rays(world, 0.4999, 0.25, np.array([0.0]), 1.0)
    assert ranges[0] == pytest.approx(0.0001, abs=1e-9)
    ranges = cast_rays(world, 0.25, 0.0001, np.array([-math.pi / 2]), 1.0)
    assert ranges[0] == pytest.approx(0.0001, abs=1e-9)


def test_start_inside_a_wall_or_outside_the_image_is_zero() -> None:
    occupied = open_room()
    occupied[:, 100] = True
    world = make_world(occupied)
    angles = np.linspace(0.0, 2 * math.pi, 8, endpoint=False)
    assert np.all(cast_rays(world, 1.005, 0.5, angles, 1.0) == 0.0)
    assert np.all(cast_rays(world, -0.5, 0.5, angles, 1.0) == 0.0)


def test_long_rays_march_in_chunks_and_stay_exact() -> None:
    occupied = open_room(100, 1200)  # 12 m long corridor, 1 m wide
    occupied[:, 1100] = True
    world = make_world(occupied)
    ranges = cast_rays(world, 0.205, 0.5, np.array([0.0, math.pi]), 12.0)
    np.testing.assert_allclose(ranges, [10.795, 0.205], atol=1e-9)
    assert np.isinf(cast_rays(world, 0.205, 0.5, np.array([0.0]), 10.0)[0])


def brute_force_ranges(
    world: World, x_m: float, y_m: float, angles_rad: np.ndarray, max_range_m: float
) -> np.ndarray:
    """Slab-intersect every wall cell (and the ring of cells around the image) as a closed square."""
    occupied_up = np.pad(world.occupied[::-1], 1, constant_values=True)
    rows_up, cols = np.nonzero(occupied_up)
    res = world.resolution_m
    x_lo = world.origin[0] + (cols - 1) * res
    y_lo = world.origin[1] + (rows_up - 1) * res
    out = np.full(len(angles_rad), np.inf)
    for i, angle in enumerate(angles_rad):
        dx, dy = math.cos(angle), math.sin(angle)
        t_enter = np.full(x_lo.shape, -np.inf)
        t_exit = np.full(x_lo.shape, np.inf)
        for lo, p, d in ((x_lo, x_m, dx), (y_lo, y_m, dy)):
            hi = lo + res
            if abs(d) < 1e-15:
                outside = (p < lo) | (p > hi)
                t_exit[outside] = -np.inf
                continue
            t1, t2 = (lo - p) / d, (hi - p) / d
            t_enter = np.maximum(t_enter, np.minimum(t1, t2))
            t_exit = np.minimum(t_exit, np.maximum(t1, t2))
        hits = t_exit >= np.maximum(t_enter, 0.0)
        if hits.any():
            distance = float(np.maximum(t_enter[hits], 0.0).min())
            if distance <= max_range_m:
                out[i] = distance
    return out


@pytest.mark.parametrize("seed", range(6))
def test_matches_brute_force_on_random_worlds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows, cols = rng.integers(15, 40, size=2)
    occupied = rng.random((rows, cols)) < 0.08
    resolution_m = float(rng.choice([0.01, 0.025, 0.05]))
    world = make_world(occupied, resolution_m=resolution_m, origin=(-0.3, 0.7))
    caster = RayCaster(world)
    free_rows, free_cols = np.nonzero(~occupied)
    angles = rng.uniform(-math.pi, math.pi, size=48)
    angles[:4] = [0.0, math.pi / 2, math.pi, -math.pi / 2]  # axis-parallel rays too
    max_range_m = float(rng.uniform(0.2, 1.5) * max(rows, cols) * resolution_m)
    for _ in range(5):
        k = rng.integers(len(free_rows))
        x_c, y_c = world.center_of(free_rows[k], free_cols[k])
        x = float(x_c) + rng.uniform(-0.45, 0.45) * resolution_m
        y = float(y_c) + rng.uniform(-0.45, 0.45) * resolution_m
        got = caster.cast_rays(x, y, angles, max_range_m)
        expected = brute_force_ranges(world, x, y, angles, max_range_m)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        assert np.isinf(got).sum() == np.isinf(expected).sum()


def test_lidar_sized_cast_matches_brute_force() -> None:
    rng = np.random.default_rng(42)
    occupied = rng.random((120, 150)) < 0.004
    world = make_world(occupied, resolution_m=0.05)
    angles = np.linspace(0.0, 2 * math.pi, 360, endpoint=False)
    got = RayCaster(world).cast_rays(3.01, 2.97, angles, 8.0)
    np.testing.assert_allclose(got, brute_force_ranges(world, 3.01, 2.97, angles, 8.0), atol=1e-9)
