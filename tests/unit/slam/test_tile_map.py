"""Copy-on-write tiles and the growing quadtree index."""

from __future__ import annotations

import numpy as np
import pytest

from backend.slam.tile_map import TiledMaps, pack_tile_keys, unpack_tile_keys


def write(maps: TiledMaps, map_id: int, ix: int, iy: int, value: float) -> None:
    maps.add(np.array([map_id]), np.array([ix]), np.array([iy]), value)


def read(maps: TiledMaps, map_id: int, ix: int, iy: int) -> float:
    return float(maps.lookup(np.array([map_id]), np.array([ix]), np.array([iy]))[0])


def test_unobserved_cells_are_zero_and_cost_no_tiles() -> None:
    maps = TiledMaps(3, 0.01, 8)
    assert read(maps, 1, 1000, -1000) == 0.0
    assert maps.unique_tile_count() == 0


def test_write_through_one_map_leaves_the_others_unchanged() -> None:
    maps = TiledMaps(3, 0.01, 8)
    write(maps, 0, 2, 3, 1.0)
    maps.share(0)  # all three maps reference map 0's tile
    assert maps.unique_tile_count() == 1
    write(maps, 1, 2, 3, 0.5)
    write(maps, 1, 4, 4, 2.0)
    assert read(maps, 0, 2, 3) == 1.0 and read(maps, 2, 2, 3) == 1.0
    assert read(maps, 1, 2, 3) == 1.5
    assert read(maps, 0, 4, 4) == 0.0 and read(maps, 2, 4, 4) == 0.0 and read(maps, 1, 4, 4) == 2.0
    assert maps.unique_tile_count() == 2  # maps 0 and 2 still share, map 1 has its own copy


def test_reorder_shares_tiles_by_reference_and_frees_unused_ones() -> None:
    maps = TiledMaps(4, 0.01, 8)
    for m in range(4):
        write(maps, m, 0, 0, float(m + 1))
    assert maps.unique_tile_count() == 4
    maps.reorder(np.array([3, 3, 3, 1]))
    assert [read(maps, m, 0, 0) for m in range(4)] == [4.0, 4.0, 4.0, 2.0]
    assert maps.unique_tile_count() == 2
    per_map = maps.memory_bytes_per_map()
    assert per_map < 8 * 8 * 4  # less than one private tile each
    # After resampling a write copies only the written map's tile.
    write(maps, 0, 1, 1, 1.0)
    assert read(maps, 1, 1, 1) == 0.0 and read(maps, 0, 1, 1) == 1.0
    assert maps.unique_tile_count() == 3
    # Freed slots are reused rather than growing the pool without end.
    for _ in range(50):
        maps.reorder(np.array([0, 0, 0, 0]))
        write(maps, 2, 5, 5, 0.1)
    assert maps.unique_tile_count() == 2


@pytest.mark.parametrize(
    "far", [(500, 0), (-500, 0), (0, 500), (0, -500), (-300, -700), (900, -20)]
)
def test_growth_in_every_direction_keeps_every_value(far: tuple[int, int]) -> None:
    maps = TiledMaps(2, 0.05, 8)
    rng = np.random.default_rng(4)
    ix = rng.integers(-40, 40, 200)
    iy = rng.integers(-40, 40, 200)
    values = rng.uniform(0.1, 1.0, 200)
    maps.add(np.zeros(200, dtype=np.int64), ix, iy, values)
    before = maps.lookup(np.zeros(200, dtype=np.int64), ix, iy)
    depth = maps.depth
    write(maps, 0, far[0], far[1], 3.0)
    write(maps, 1, -far[0], -far[1], 2.0)
    assert maps.depth > depth
    np.testing.assert_array_equal(maps.lookup(np.zeros(200, dtype=np.int64), ix, iy), before)
    assert read(maps, 0, *far) == 3.0
    assert read(maps, 1, -far[0], -far[1]) == 2.0
    assert read(maps, 1, *far) == 0.0
    tx0, ty0, tx1, ty1 = maps.tile_bounds
    assert tx1 - tx0 == ty1 - ty0 == 2**maps.depth  # the root stays a square of 2^depth tiles


@pytest.mark.parametrize(
    "far", [(500, 0), (-500, 0), (0, 500), (0, -500), (-300, -700), (900, -20)]
)
def test_resampling_after_growth_keeps_every_map_and_frees_what_none_holds(
    far: tuple[int, int],
) -> None:
    """Resampling looks only at the written part of the grown root: nothing outside it may
    be lost, and tiles no map holds any more are freed."""
    maps = TiledMaps(3, 0.05, 8)
    write(maps, 0, 0, 0, 1.0)
    write(maps, 1, far[0], far[1], 2.0)  # grows the root; the old tiles move inside it
    write(maps, 2, -far[0], -far[1], 3.0)
    write(maps, 2, 1, 1, 4.0)
    maps.reorder(np.array([2, 2, 1]))
    assert [read(maps, m, -far[0], -far[1]) for m in range(3)] == [3.0, 3.0, 0.0]
    assert [read(maps, m, 1, 1) for m in range(3)] == [4.0, 4.0, 0.0]
    assert [read(maps, m, *far) for m in range(3)] == [0.0, 0.0, 2.0]
    assert read(maps, 0, 0, 0) == 0.0  # map 0's own tile went with it
    assert maps.unique_tile_count() == 3  # map 2's two tiles (shared), map 1's far tile
    assert set(maps.tiles_of(2)) == {(far[0] // 8, far[1] // 8)}


def test_repeated_cells_add_up_and_clamp() -> None:
    maps = TiledMaps(1, 0.01, 8, log_odds_min=-1.0, log_odds_max=2.0)
    maps.add(np.zeros(3, dtype=np.int64), np.array([1, 1, 2]), np.array([1, 1, 2]), 0.75)
    assert read(maps, 0, 1, 1) == 1.5
    maps.add(np.zeros(1, dtype=np.int64), np.array([1]), np.array([1]), 5.0)
    assert read(maps, 0, 1, 1) == 2.0
    maps.add(np.zeros(1, dtype=np.int64), np.array([2]), np.array([2]), -9.0)
    assert read(maps, 0, 2, 2) == -1.0


def test_tiles_of_identifies_content_by_slot_and_version() -> None:
    maps = TiledMaps(2, 0.01, 8)
    write(maps, 0, -1, -1, 1.0)
    maps.share(0)
    assert maps.tiles_of(0) == maps.tiles_of(1)
    assert list(maps.tiles_of(0)) == [(-1, -1)]
    before = maps.tiles_of(0)
    write(maps, 0, -2, -2, 1.0)  # same tile, now private to map 0
    assert maps.tiles_of(0) != before and maps.tiles_of(1) == before
    np.testing.assert_array_equal(maps.tile(1, -1, -1)[7, 7], 1.0)
    assert maps.dense(0, (-2, -2, 0, 0)).tolist() == [[1.0, 0.0], [0.0, 1.0]]


def test_rejects_bad_geometry() -> None:
    with pytest.raises(ValueError):
        TiledMaps(1, 0.01, 12)
    with pytest.raises(ValueError):
        TiledMaps(0, 0.01, 8)


def test_tile_signatures_agree_with_tiles_of() -> None:
    maps = TiledMaps(2, 0.01, 8)
    for ix, iy in [(-20, 3), (5, -9), (40, 40), (-1, -1)]:
        write(maps, 0, ix, iy, 1.0)
    maps.share(0)
    write(maps, 1, 41, 41, 1.0)
    for map_id in (0, 1):
        keys, signatures = maps.tile_signatures(map_id)
        tx, ty = unpack_tile_keys(keys)
        listed = maps.tiles_of(map_id)
        assert list(zip(tx.tolist(), ty.tolist(), strict=True)) == sorted(listed)
        expected = [(slot << 32) | version for slot, version in (listed[k] for k in sorted(listed))]
        assert signatures.tolist() == expected
    assert maps.tile_signatures(0)[1].tolist() != maps.tile_signatures(1)[1].tolist()


def test_tile_keys_round_trip_and_sort_like_tuples() -> None:
    pairs = [(-3, 7), (-3, -8), (0, 0), (12, -1), (-100000, 99999)]
    keys = pack_tile_keys(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))
    tx, ty = unpack_tile_keys(keys)
    assert list(zip(tx.tolist(), ty.tolist(), strict=True)) == pairs
    order = np.argsort(keys)
    assert [pairs[i] for i in order] == sorted(pairs)


def test_dense_on_tile_edges_copies_tiles_with_the_values_a_lookup_reads() -> None:
    rng = np.random.default_rng(3)
    maps = TiledMaps(2, 0.01, 8)
    ix, iy = rng.integers(-40, 40, 300), rng.integers(-30, 50, 300)
    maps.add(np.array(1), ix, iy, rng.normal(size=300).astype(np.float32))
    for bounds in (maps.cell_bounds(1), (-48, -32, 48, 56), (-45, -30, 41, 51)):
        assert bounds is not None
        x0, y0, x1, y1 = bounds
        yy, xx = np.mgrid[y0:y1, x0:x1]
        np.testing.assert_array_equal(maps.dense(1, bounds), maps.lookup(np.array(1), xx, yy))


def test_set_tiles_writes_whole_tiles_into_a_covered_root() -> None:
    maps = TiledMaps(1, 0.01, 4, log_odds_min=-2.0, log_odds_max=0.0)
    maps.cover(-3, 1, 2, 5)
    cells = -np.arange(2 * 16, dtype=np.float32).reshape(2, 4, 4) / 10
    maps.set_tiles(0, np.array([-3, 2]), np.array([5, 1]), cells)
    np.testing.assert_array_equal(maps.tile(0, -3, 5), cells[0])
    np.testing.assert_array_equal(maps.tile(0, 2, 1), np.maximum(cells[1], -2.0))  # clamped
    np.testing.assert_array_equal(maps.tiles_at(0, np.array([2, 0]), np.array([1, 0]))[1], 0.0)
    assert set(maps.tiles_of(0)) == {(-3, 5), (2, 1)}
    with pytest.raises(ValueError):
        maps.set_tiles(0, np.array([2]), np.array([1]), cells[:1])  # already written
    with pytest.raises(ValueError):
        maps.set_tiles(0, np.array([400]), np.array([1]), cells[:1])  # outside the root


class EveryTileResampled(TiledMaps):
    """Resampling as defined: copy every written tile, count every reference again."""

    def reorder(self, parents: np.ndarray) -> None:
        rows, cols = self._used_rows, self._used_cols
        self._index[:, rows, cols] = self._index[np.asarray(parents), rows, cols]
        counts = np.bincount(self._index[:, rows, cols].ravel(), minlength=self._pool.shape[0])
        counts[0] = 0
        released = np.flatnonzero((self._refcount > 0) & (counts == 0))
        self._refcount = counts.astype(np.int64)
        self._release(released)


def test_resampling_only_where_maps_differ_is_resampling_every_tile() -> None:
    """Writes near a moving 'robot' into every map, resampling in between: the index, the
    reference counts and the order of free slots (so every later slot) stay the same."""
    rng = np.random.default_rng(11)
    fast, full = TiledMaps(6, 0.01, 4), EveryTileResampled(6, 0.01, 4)
    centre = np.zeros(2)
    for step in range(300):
        centre += rng.normal(scale=3.0, size=2)
        ids = np.repeat(np.arange(6), 5)
        ix = (centre[0] + rng.normal(scale=4.0, size=ids.size)).astype(np.int64)
        iy = (centre[1] + rng.normal(scale=4.0, size=ids.size)).astype(np.int64)
        for maps in (fast, full):
            maps.add(ids, ix, iy, 0.5)
        if step % 3 != 2:
            parents = np.sort(rng.integers(0, 6, 6)) if step % 5 else np.full(6, step % 6)
            fast.reorder(parents)
            full.reorder(parents)
        np.testing.assert_array_equal(fast._index, full._index)
        np.testing.assert_array_equal(fast._refcount, full._refcount)
        count = fast._free_count
        assert count == full._free_count
        np.testing.assert_array_equal(fast._free_slots[:count], full._free_slots[:count])
    assert not fast._differ.all()  # most of the map is shared by every map again
