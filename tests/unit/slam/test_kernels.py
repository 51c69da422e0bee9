"""The compiled kernels (backend/slam/kernels) against the numpy versions they replace."""

from __future__ import annotations

import numpy as np
import pytest

from backend.slam.kernels import beams, likelihood, rays, tiles, walls
from backend.slam.tile_map import TiledMaps


def random_maps(seed: int, maps: int = 6, cells: int = 3000, tile: int = 8) -> TiledMaps:
    """Maps with hits scattered over a few tiles, shared in part (as after resampling)."""
    rng = np.random.default_rng(seed)
    tiled = TiledMaps(maps, 0.01, tile, 0.0, 8.0)
    ids = rng.integers(0, maps, cells)
    ix, iy = rng.integers(-40, 40, cells), rng.integers(-30, 50, cells)
    tiled.add(ids, ix, iy, rng.choice([0.85, 1.7, 2.55], cells))
    tiled.reorder(rng.integers(0, maps, maps))
    tiled.add(ids[:500], ix[:500] + 1, iy[:500], 0.85)
    return tiled


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lookup_matches_numpy_inside_and_outside_the_root(seed: int) -> None:
    maps = random_maps(seed)
    rng = np.random.default_rng(seed + 10)
    k = 5000
    ids = rng.integers(0, maps.map_count, k)
    ix, iy = rng.integers(-200, 200, k), rng.integers(-200, 200, k)
    ix[: k // 2], iy[: k // 2] = rng.integers(-40, 42, k // 2), rng.integers(-30, 50, k // 2)
    expected = tiles.lookup_numpy(*maps.tables(), ids, ix, iy)
    got = tiles.lookup(*maps.tables(), ids, ix, iy)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, expected)
    assert np.count_nonzero(expected) > 100  # the test looks at mapped cells too
    np.testing.assert_array_equal(maps.lookup(ids, ix, iy), expected)


@pytest.mark.parametrize(("seed", "window", "threshold"), [(0, 2, 0.425), (1, 1, 1.2), (2, 3, 2.0)])
def test_nearest_obstacle_matches_numpy_bit_for_bit(
    seed: int, window: int, threshold: float
) -> None:
    maps = random_maps(seed)
    rng = np.random.default_rng(seed + 20)
    n, beams = maps.map_count * 3, 36
    ids = rng.integers(0, maps.map_count, n)
    u = rng.uniform(-50, 50, (n, beams))
    v = rng.uniform(-40, 60, (n, beams))
    args = (*maps.tables(), ids, u, v, window, threshold)
    expected = likelihood.nearest_obstacle_d2_numpy(*args)
    got = likelihood.nearest_obstacle_d2(*args)
    assert got.dtype == np.float32 and got.shape == (n, beams)
    np.testing.assert_array_equal(got, expected)
    assert np.isfinite(expected).mean() > 0.2 and np.isinf(expected).any()


def random_poses(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses ``(n, 3)`` near the origin, and a scan's ranges and angles ``(36,)``."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-0.2, 0.4, n), rng.uniform(-np.pi, np.pi, n)]
    )
    return poses, rng.uniform(0.05, 0.5, 36), np.radians(10.0 * np.arange(36))


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.04, -0.01)])
def test_beam_endpoints_match_numpy_bit_for_bit(offset: tuple[float, float]) -> None:
    poses, ranges, angles = random_poses(0, 50)
    ranges[3] = np.nan  # no return: NaN end points, as numpy gives them
    expected = beams.endpoints_numpy(poses, *offset, ranges, angles)
    got = beams.endpoints(poses, *offset, ranges, angles)
    for a, b in zip(got, expected, strict=True):
        assert a.shape == (50, 36)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("order", ["ascending", "shuffled", "one map"])
def test_hit_cells_match_numpy(order: str) -> None:
    poses, ranges, angles = random_poses(1, 40)
    ids = {
        "ascending": np.arange(40),
        "shuffled": np.random.default_rng(2).permutation(40),
        "one map": np.zeros(40, dtype=np.int64),
    }[order]
    expected = beams.hit_cells_numpy(ids, poses, 0.01, 0.0, ranges, angles, 0.01)
    got = beams.hit_cells(ids, poses, 0.01, 0.0, ranges, angles, 0.01)
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    assert got[0].size < 40 * 36 if order == "one map" else got[0].size > 30 * 36


@pytest.mark.parametrize(("stride", "reach_m"), [(1, None), (3, 0.5), (2, 2.0)])
def test_free_rays_match_numpy_bit_for_bit(stride: int, reach_m: float | None) -> None:
    from backend.slam.geometry import SensorGeometry
    from backend.slam.occupancy_mapping import InverseSensorModel, free_rays, free_rays_numpy

    angles = tuple(np.radians(np.linspace(-120, 120, 90)))
    sensor = SensorGeometry("lidar", angles, 1.0, min_range_m=0.05, offset_m=(0.03, -0.01))
    model = InverseSensorModel(free_range_m=reach_m)
    rng = np.random.default_rng(stride)
    for _ in range(20):
        ranges = rng.uniform(-0.1, 1.3, 90)
        ranges[rng.random(90) < 0.2] = np.nan
        ranges[:4] = (np.inf, -np.inf, 0.0, 1.0)  # beyond, nothing, too close, at the range
        pose = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)])
        got = free_rays(pose, ranges, sensor, model, stride)
        expected = free_rays_numpy(pose, ranges, sensor, model, stride)
        for a, b in zip(got, expected, strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
    nothing = free_rays(pose, np.full(90, -1.0), sensor, model, stride)
    assert all(a.size == 0 for a in nothing)


@pytest.mark.parametrize(("seed", "window", "threshold"), [(0, 2, 0.425), (1, 1, 1.2)])
def test_nearest_obstacle_at_beam_ends_matches_numpy_bit_for_bit(
    seed: int, window: int, threshold: float
) -> None:
    maps = random_maps(seed)
    rng = np.random.default_rng(seed + 30)
    n = maps.map_count * 4
    ids = rng.integers(0, maps.map_count, n)
    poses = np.column_stack(
        [rng.uniform(-0.2, 0.2, n), rng.uniform(-0.1, 0.3, n), rng.uniform(-np.pi, np.pi, n)]
    )
    ranges, angles = rng.uniform(0.02, 0.3, 36), np.radians(10.0 * np.arange(36))
    args = (*maps.tables(), ids, poses, 0.02, 0.0, ranges, angles, 0.01, window, threshold)
    expected = likelihood.beam_nearest_d2_numpy(*args)
    got = likelihood.beam_nearest_d2(*args)
    assert got.dtype == np.float32 and got.shape == (n, 36)
    np.testing.assert_array_equal(got, expected)
    assert np.isfinite(expected).mean() > 0.1 and np.isinf(expected).any()


@pytest.mark.parametrize("beam_count", [36, 90])
def test_wall_segments_match_numpy(beam_count: int) -> None:
    """The same walls on scans of a square room (a full turn of 36 beams, whose runs wrap
    around, and a half turn of 90), to the last bits of the sums."""
    from backend.slam.geometry import SensorGeometry
    from backend.slam.wall_directions import wall_segments, wall_segments_numpy

    angles = np.radians(np.arange(beam_count) * (10.0 if beam_count == 36 else 2.0) - 90.0)
    sensor = SensorGeometry("ir", tuple(angles), 0.7, noise_sd_m=0.01)
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(200):
        x, y, theta = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi)
        # A square room of half-width 0.5 m around the origin, seen from (x, y, theta).
        c, s = np.cos(theta + angles), np.sin(theta + angles)
        with np.errstate(divide="ignore"):
            to_wall = np.minimum.reduce(
                [np.where(c > 0, (0.5 - x) / c, np.inf), np.where(c < 0, (-0.5 - x) / c, np.inf),
                 np.where(s > 0, (0.5 - y) / s, np.inf), np.where(s < 0, (-0.5 - y) / s, np.inf)]
            )  # fmt: skip
        ranges = to_wall + rng.normal(0, 0.005, beam_count)
        ranges[(ranges >= 0.7) | (rng.random(beam_count) < 0.1)] = np.nan
        got, expected = wall_segments(ranges, sensor), wall_segments_numpy(ranges, sensor)
        assert len(got) == len(expected)
        np.testing.assert_allclose(got.angle_rad, expected.angle_rad, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.angle_sd_rad, expected.angle_sd_rad, rtol=1e-12)
        found += len(got)
    assert found > 200


def test_warm_up_compiles_every_kernel() -> None:
    from backend.slam.kernels import warm_up

    assert warm_up() >= 0.0


def random_segments(seed: int, n: int = 400) -> tuple[np.ndarray, ...]:
    """Segments in cells: from anywhere, in every direction, some along grid lines, some
    through corners, some shorter than a cell."""
    rng = np.random.default_rng(seed)
    u0, v0 = rng.uniform(-30, 30, n), rng.uniform(-30, 30, n)
    length, angle = rng.uniform(0, 70, n), rng.uniform(-np.pi, np.pi, n)
    u1, v1 = u0 + length * np.cos(angle), v0 + length * np.sin(angle)
    u0[:40], v0[:40] = np.round(u0[:40]), np.round(v0[:40])  # on grid lines and corners
    u1[:20], v1[:20] = u0[:20] + 7.0, v0[:20] + 7.0  # through corners
    u1[20:30], v1[20:30] = u0[20:30], v0[20:30] - 5.0  # along a grid line
    u1[30:35], v1[30:35] = u0[30:35] + 0.2, v0[30:35] + 0.1  # within one cell
    u1[35:40], v1[35:40] = u0[35:40], v0[35:40]  # a point
    return u0, v0, u1, v1


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_traverse_cells_matches_numpy_bit_for_bit(seed: int) -> None:
    segments = random_segments(seed)
    expected = rays.traverse_cells_numpy(*segments)
    got = rays.traverse_cells(*segments)
    for a, b in zip(got, expected, strict=True):
        assert a.dtype == np.int64
        np.testing.assert_array_equal(a, b)
    assert rays.traverse_cells(*(np.zeros(0) for _ in range(4)))[0].size == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("checked", [True, False])
@pytest.mark.parametrize("far_apart", [False, True])
def test_free_cells_of_rays_match_numpy(seed: int, checked: bool, far_apart: bool) -> None:
    """The cells cleared by rays that went through no wall, each once, as numpy finds them
    (rays close together, made distinct on a bitmap; and far apart, by sorting)."""
    u0, v0, u1, v1 = random_segments(seed)
    if far_apart:  # half the rays 50 m away: a bounding box far larger than the cells
        for a in (u0, u1):
            a[::2] += 5000.0
    seg, ix, iy = rays.traverse_cells(u0, v0, u1, v1)
    rng = np.random.default_rng(seed + 40)
    clears = rng.random(seg.size) < 0.9
    level = (
        rng.choice(
            np.array([0.0, 0.85, 2.55, 3.4], dtype=np.float32), seg.size, p=[0.7, 0.2, 0.05, 0.05]
        )
        if checked
        else np.zeros(0, dtype=np.float32)
    )
    args = (seg, ix, iy, clears, level, u0.size, 2.5, 2)
    expected = rays.free_of_rays_numpy(*args)
    got = rays.free_of_rays(*args)
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    assert expected[0].size > 100


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("check", [True, False])
def test_cleared_cells_match_numpy(seed: int, check: bool) -> None:
    """Traversal, blocking against a map and the distinct cells, in one kernel."""
    maps = random_maps(seed)
    u0, v0, u1, v1 = (a * 0.5 for a in random_segments(seed))  # mostly over the mapped tiles
    args = (u0, v0, u1, v1, *maps.tables(), 2, check, 2.5, 2)
    expected = rays.cleared_cells_numpy(*args)
    got = rays.cleared_cells(*args)
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    unchecked = rays.cleared_cells_numpy(*args[:10], False, 2.5, 2)
    assert expected[0].size > 100
    assert (expected[0].size < unchecked[0].size) == check  # walls blocked some rays


def test_traversed_cells_are_connected_and_run_from_start_to_end() -> None:
    # Off the grid lines (a start on a line lies in the cell the segment goes on into).
    u0, v0, u1, v1 = (a[40:] for a in random_segments(5))
    segment, ix, iy = rays.traverse_cells(u0, v0, u1, v1)
    first = np.r_[True, segment[1:] != segment[:-1]]
    last = np.r_[segment[1:] != segment[:-1], True]
    np.testing.assert_array_equal(ix[first], np.floor(u0[segment[first]]))
    np.testing.assert_array_equal(iy[first], np.floor(v0[segment[first]]))
    np.testing.assert_array_equal(ix[last], np.floor(u1[segment[last]]))
    np.testing.assert_array_equal(iy[last], np.floor(v1[segment[last]]))
    steps = np.abs(np.diff(ix)) + np.abs(np.diff(iy))
    assert np.all(steps[~last[:-1]] == 1)  # one cell to the next, never diagonally


def check_refcounts(maps: TiledMaps) -> None:
    """Every slot's reference count is the number of index entries that point at it."""
    index, pool = maps.tables()[:2]
    counts = np.bincount(index.ravel(), minlength=pool.shape[0])
    counts[0] = 0
    np.testing.assert_array_equal(maps._refcount, counts)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("cells_unique", [False, True])
def test_compiled_add_writes_what_the_numpy_add_writes(seed: int, cells_unique: bool) -> None:
    """The same writes (copy-on-write tiles, repeated cells, clamping, a growing root and pool,
    resampling in between) through :meth:`TiledMaps.add` and :meth:`TiledMaps.add_numpy`."""
    rng = np.random.default_rng(seed)
    count = 5
    compiled, reference = (TiledMaps(count, 0.01, 8, -2.0, 3.0) for _ in range(2))
    for step in range(30):
        k = int(rng.integers(1, 400))
        ids = rng.integers(0, count, k)
        spread = 10 + 6 * step  # the maps grow outwards: the root and the pool grow
        ix, iy = rng.integers(-spread, spread, k), rng.integers(-spread, spread, k)
        if cells_unique:
            key = np.unique(np.stack([ids, ix, iy]), axis=1)
            ids, ix, iy = key
        delta = rng.choice([0.85, -0.4, 1.7], ids.size).astype(np.float32)
        compiled.add(ids, ix, iy, delta, cells_unique=cells_unique)
        reference.add_numpy(ids, ix, iy, delta, cells_unique=cells_unique)
        if step % 4 == 3:
            parents = np.sort(rng.integers(0, count, count))
            compiled.reorder(parents)
            reference.reorder(parents)
        check_refcounts(compiled)
        assert compiled.unique_tile_count() == reference.unique_tile_count()
    assert compiled.tile_bounds == reference.tile_bounds
    for m in range(count):
        bounds = reference.cell_bounds(m)
        assert compiled.cell_bounds(m) == bounds and bounds is not None
        np.testing.assert_array_equal(compiled.dense(m, bounds), reference.dense(m, bounds))
        assert compiled.tiles_of(m).keys() == reference.tiles_of(m).keys()
    np.testing.assert_array_equal(compiled._differ, reference._differ)
    assert (compiled._used_rows, compiled._used_cols) == (
        reference._used_rows,
        reference._used_cols,
    )


def test_a_write_bumps_the_version_of_exactly_the_tiles_written() -> None:
    maps = TiledMaps(2, 0.01, 8)
    maps.add(np.array([0, 0, 1]), np.array([0, 1, 20]), np.array([0, 0, 0]), 1.0)
    before = {m: maps.tiles_of(m) for m in range(2)}
    maps.add(np.array([0, 0]), np.array([2, 3]), np.array([1, 1]), 1.0)  # tile (0, 0) of map 0
    after = {m: maps.tiles_of(m) for m in range(2)}
    assert after[1] == before[1]
    slot, version = before[0][(0, 0)]
    assert after[0][(0, 0)] == (slot, version + 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_reorder_moves_what_the_numpy_reorder_moves(seed: int) -> None:
    rng = np.random.default_rng(seed)
    compiled, reference = random_maps(seed, maps=7), random_maps(seed, maps=7)
    for _ in range(6):
        parents = np.sort(rng.integers(0, 7, 7))
        compiled.reorder(parents)
        reference.reorder_numpy(parents)
        np.testing.assert_array_equal(compiled.tables()[0], reference.tables()[0])
        np.testing.assert_array_equal(compiled._refcount, reference._refcount)
        np.testing.assert_array_equal(compiled._differ, reference._differ)
        assert sorted(compiled._free_slots[: compiled._free_count]) == sorted(
            reference._free_slots[: reference._free_count]
        )
        check_refcounts(compiled)
        ids = rng.integers(0, 7, 300)
        ix, iy = rng.integers(-60, 60, 300), rng.integers(-60, 60, 300)
        compiled.add(ids, ix, iy, 0.85)
        reference.add(ids, ix, iy, 0.85)
    compiled.share(3)
    reference.share(3)
    assert compiled.unique_tile_count() == reference.unique_tile_count()
    assert not compiled._differ.any()


def test_every_kernel_is_cached_on_disk_and_releases_the_gil() -> None:
    from numba.core.registry import CPUDispatcher

    kernels = [
        value
        for module in (tiles, likelihood, rays, beams, walls)
        for value in vars(module).values()
        if isinstance(value, CPUDispatcher)
    ]
    assert len(kernels) >= 6
    for dispatcher in kernels:
        assert dispatcher.targetoptions["nogil"] is True
        assert type(dispatcher._cache).__name__ == "FunctionCache"  # not NullCache
