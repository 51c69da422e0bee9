"""The live view's map hygiene (backend/slam/live_hygiene.py, through live_map.LiveMap): the
tiles the viewers are sent lose lone dots and free rays beyond the walls, tile borders do not
matter, what is sent is the same as cleaning the whole map from scratch, and a change costs
the tiles near it only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.slam.engine import SlamEngine
from backend.slam.geometry import SensorGeometry
from backend.slam.grid_map import OccupancyGrid
from backend.slam.live_hygiene import OCCUPIED_FROM, RAY_EXTENT_CELLS, LiveHygiene, clean_tiles
from backend.slam.live_map import LiveMap
from backend.slam.map_hygiene import free_rays, lone_occupied, reach_cells
from backend.slam.observation import Observation
from backend.slam.occupancy_mapping import display_bytes
from backend.slam.settings import SlamSettings
from backend.slam.tile_map import TiledMaps

RES, S = 0.01, 32
UNKNOWN = 255
K = reach_cells(RES)  # 5 cells


class Scene:
    """A hit map and a free layer written by hand, the live map over them, and a viewer's copy
    of what it was sent (cells rows-down per tile, as ChangedTile has them)."""

    def __init__(self, resolution_m: float = RES, tile_size: int = S) -> None:
        self.size = tile_size
        self.hits = TiledMaps(1, resolution_m, tile_size, 0.0, 8.0)
        self.free = TiledMaps(1, resolution_m, tile_size, -4.0, 0.0)
        self.live = LiveMap(resolution_m, tile_size)
        self.client: dict[tuple[int, int], np.ndarray] = {}

    def hit(self, ix: object, iy: object, times: int = 2) -> None:
        """Two hits make a cell occupied; three confirm it where no beam passed (2.55 >= 2.4)."""
        ix, iy = np.broadcast_arrays(np.atleast_1d(ix), np.atleast_1d(iy))
        self.hits.add(np.zeros(ix.size, dtype=np.int64), ix.ravel(), iy.ravel(), 0.85 * times)

    def clear(self, ix: object, iy: object) -> None:
        ix, iy = np.broadcast_arrays(np.atleast_1d(ix), np.atleast_1d(iy))
        self.free.add(np.zeros(ix.size, dtype=np.int64), ix.ravel(), iy.ravel(), -1.0)

    def room(self, x0: int, y0: int, x1: int, y1: int, every: int = 1) -> None:
        """Walls on the rectangle's edges (a hit every ``every`` cells), free space inside."""
        xs, ys = np.arange(x0, x1 + 1, every), np.arange(y0, y1 + 1, every)
        self.hit(xs, y0)
        self.hit(xs, y1)
        self.hit(x0, ys)
        self.hit(x1, ys)
        gx, gy = np.meshgrid(np.arange(x0 + 1, x1), np.arange(y0 + 1, y1))
        self.clear(gx, gy)

    def send(self) -> set[tuple[int, int]]:
        tiles = self.live.changed_tiles(self.hits, 0, self.free)
        for tile in tiles:
            self.client[(tile.tx, tile.ty)] = tile.cells
        return {(tile.tx, tile.ty) for tile in tiles}

    def shown(self, ix: int, iy: int) -> int:
        """The display byte the viewer holds for cell (ix, iy)."""
        size = self.size
        tx, ty = ix // size, iy // size
        cells = self.client.get((tx, ty))
        return UNKNOWN if cells is None else int(cells[size - 1 - (iy - ty * size), ix - tx * size])

    def from_scratch(self) -> dict[tuple[int, int], np.ndarray]:
        return {(t.tx, t.ty): t.cells for t in self.live.all_tiles(self.hits, 0, self.free)}

    def assert_client_is_from_scratch(self) -> None:
        truth = self.from_scratch()
        assert truth.keys() <= self.client.keys()
        unknown = np.full((self.size, self.size), UNKNOWN, dtype=np.uint8)
        for key, cells in self.client.items():
            np.testing.assert_array_equal(cells, truth.get(key, unknown), err_msg=str(key))


def occupied(byte: int) -> bool:
    return OCCUPIED_FROM <= byte < UNKNOWN


def test_a_lone_dot_is_not_sent_and_comes_back_when_more_hits_confirm_it() -> None:
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.hit(30, 30)  # two hits in the middle of the room: drawn black, alone
    scene.send()
    assert scene.shown(30, 30) == UNKNOWN
    assert scene.hits.lookup(np.array(0), np.array(30), np.array(30)) > 0  # the map keeps it
    assert occupied(scene.shown(0, 30)) and occupied(scene.shown(30, 60))  # the walls stay
    # Three hits more (4.25 - 1 for the passes): confirmed, a chair leg seen again and again.
    scene.hit(30, 30, times=3)
    assert (0, 0) in scene.send()
    assert occupied(scene.shown(30, 30))
    scene.assert_client_is_from_scratch()


def test_a_lone_dot_comes_back_when_a_hit_lands_near_it() -> None:
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.hit(20, 40)
    scene.send()
    assert scene.shown(20, 40) == UNKNOWN
    scene.hit(20 + K, 40)  # 5 cm away: the two belong to one wall
    scene.send()
    assert occupied(scene.shown(20, 40)) and occupied(scene.shown(20 + K, 40))
    scene.hit(20 + K, 40, times=-2)  # the other one goes again (another particle's map)
    scene.send()
    assert scene.shown(20, 40) == UNKNOWN
    scene.assert_client_is_from_scratch()


def test_a_lone_pair_goes_and_three_in_a_row_stay() -> None:
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.hit([20, 21], 40)
    scene.send()
    assert scene.shown(20, 40) == scene.shown(21, 40) == UNKNOWN
    scene.hit(22, 40)
    scene.send()
    assert all(occupied(scene.shown(x, 40)) for x in (20, 21, 22))


def test_a_wall_with_sparse_hits_stays() -> None:
    """The simulated IR's walls at 1 cm: a hit every few cm, none touching another."""
    scene = Scene()
    scene.room(0, 0, 60, 48, every=4)
    scene.send()
    for x in range(0, 61, 4):
        assert occupied(scene.shown(x, 0)) and occupied(scene.shown(x, 48))
    assert scene.shown(30, 20) < OCCUPIED_FROM  # the room's free space is sent too


def test_a_free_ray_beyond_a_wall_is_not_sent() -> None:
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.hit(40, 60, times=-2)  # a gap in the top wall ...
    scene.clear(40, np.arange(60, 85))  # ... that a beam slipped through, 24 cells out
    scene.send()
    assert all(scene.shown(40, y) == UNKNOWN for y in range(60, 85))  # the gap cell too
    assert scene.shown(40, 59) < OCCUPIED_FROM and scene.shown(30, 30) < OCCUPIED_FROM
    assert scene.free.lookup(np.array(0), np.array(40), np.array(80)) < 0  # the map keeps it
    scene.assert_client_is_from_scratch()


def test_a_ray_into_unexplored_space_through_an_opening_stays() -> None:
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.hit(np.arange(21, 60), 60, times=-2)  # no wall seen on most of the top side yet
    scene.clear(np.arange(21, 60), 60)
    scene.clear(40, np.arange(61, 85))
    scene.send()
    assert all(scene.shown(40, y) < OCCUPIED_FROM for y in range(61, 85))


def test_cleaning_across_a_tile_border() -> None:
    """A hit in one tile decides whether a dot in the next is lone: that tile is sent again
    although nothing in it changed; a ray through two tiles goes in both."""
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.hit(S - 2, 20)  # tile (0, 0), two cells from its right edge
    scene.send()
    assert scene.shown(S - 2, 20) == UNKNOWN
    scene.hit(S + 2, 20)  # tile (1, 0): four cells away
    sent = scene.send()
    assert sent >= {(0, 0), (1, 0)}
    assert occupied(scene.shown(S - 2, 20)) and occupied(scene.shown(S + 2, 20))
    # A ray from the top wall up across the border between tiles (1, 1) and (1, 2).
    scene.hit(50, 60, times=-2)
    scene.clear(50, np.arange(60, 2 * S + 14))
    scene.send()
    assert all(scene.shown(50, y) == UNKNOWN for y in range(60, 2 * S + 14))
    scene.assert_client_is_from_scratch()


def test_a_ray_is_followed_two_tiles_and_a_longer_one_stays() -> None:
    """The live view's bound: a ray whose thin group spans more than RAY_EXTENT_CELLS stays."""
    span = RAY_EXTENT_CELLS
    for length, removed in ((span - 2 * K, True), (span + 10, False)):
        scene = Scene()
        scene.room(0, 0, 60, 60)
        scene.hit(40, 60, times=-2)
        scene.clear(40, np.arange(60, 61 + K + length))  # the zone stretch, then the piece
        scene.send()
        tip = 60 + K + length
        assert (scene.shown(40, tip) == UNKNOWN) is removed
        scene.assert_client_is_from_scratch()


def random_scene(rng: np.random.Generator, size: int, resolution_m: float, tile: int) -> Scene:
    scene = Scene(resolution_m, tile)
    scene.room(0, 0, size, size, every=int(rng.integers(1, 5)))
    return scene


def random_edit(scene: Scene, rng: np.random.Generator, size: int) -> None:
    """A few of what a step does: hits, lost hits, cleared cells, beams through gaps."""
    for _ in range(int(rng.integers(1, 6))):
        kind = rng.integers(0, 5)
        x, y = (int(v) for v in rng.integers(-5, size + 5, 2))
        if kind == 0:
            scene.hit(x, y, times=int(rng.integers(1, 4)))
        elif kind == 1:
            scene.hit(x, y, times=-2)  # another best particle: a hit less
        elif kind == 2:
            gx, gy = np.meshgrid(np.arange(x, x + int(rng.integers(1, 8))), np.arange(y, y + 2))
            scene.clear(gx, gy)
        else:  # a beam: a line of free cells in some direction
            angle = rng.uniform(0, 2 * math.pi)
            steps = np.arange(int(rng.integers(5, 60)))
            scene.clear(
                np.floor(x + steps * math.cos(angle)).astype(int),
                np.floor(y + steps * math.sin(angle)).astype(int),
            )


@pytest.mark.parametrize(
    ("seed", "resolution_m", "tile"),
    [(seed, RES, S) for seed in range(4)]
    + [(4, 0.05, S), (5, 0.005, S), (6, RES, 8), (7, RES, 16)],
)
def test_what_is_sent_is_the_whole_map_cleaned_from_scratch(
    seed: int, resolution_m: float, tile: int
) -> None:
    """Step after step, a viewer's copy is what cleaning the whole map at once gives (at 1 cm,
    5 cm and 5 mm cells, and with tiles smaller than the rules' reach)."""
    rng = np.random.default_rng(seed)
    size = 100
    scene = random_scene(rng, size, resolution_m, tile)
    removed = {"lone_occupied": 0, "free_rays": 0}
    for _ in range(25):
        random_edit(scene, rng, size)
        scene.send()
        scene.assert_client_is_from_scratch()
        for kind, count in scene.live.hygiene.removed_counts().items():
            removed[kind] += count
    assert removed["lone_occupied"] > 0 and removed["free_rays"] > 0  # both rules at work


def test_the_live_rules_are_the_exports_on_the_cells_as_drawn() -> None:
    """From scratch, with rays shorter than the bound, the live view removes what the
    export's rules remove from the cells the dashboard draws."""
    rng = np.random.default_rng(3)
    size = 90
    for _ in range(5):
        scene = random_scene(rng, size, RES, S)
        for _ in range(10):
            random_edit(scene, rng, size)
        tiles = scene.from_scratch()
        keys = sorted(tiles)
        level = np.stack(
            [scene.hits.tile(0, tx, ty) + scene.free.tile(0, tx, ty) for tx, ty in keys]
        )
        raw, confirmed = display_bytes(level), level >= 2.4
        cleaned = clean_tiles(RES, S, keys, raw, confirmed)
        dense_raw, dense_clean, dense_conf = (
            lay_out(keys, stack) for stack in (raw, cleaned, confirmed)
        )
        occ = (dense_raw >= OCCUPIED_FROM) & (dense_raw != UNKNOWN)
        lone = lone_occupied(occ, K, dense_conf)
        rays = free_rays(dense_raw < OCCUPIED_FROM, occ & ~lone, K, max_extent=None)
        bound = free_rays(dense_raw < OCCUPIED_FROM, occ & ~lone, K, RAY_EXTENT_CELLS)
        if not np.array_equal(rays, bound):
            continue  # a ray longer than the bound: the live view keeps it, by design
        expected = np.where(lone | rays, np.uint8(UNKNOWN), dense_raw)
        np.testing.assert_array_equal(dense_clean, expected)


def lay_out(keys: list[tuple[int, int]], stack: np.ndarray) -> np.ndarray:
    """Tiles (rows up) side by side on one grid, rows up; unknown where no tile is."""
    tx0, ty0 = min(k[0] for k in keys), min(k[1] for k in keys)
    width = (max(k[0] for k in keys) - tx0 + 1) * S
    height = (max(k[1] for k in keys) - ty0 + 1) * S
    fill = UNKNOWN if stack.dtype == np.uint8 else False
    out = np.full((height, width), fill, dtype=stack.dtype)
    for (tx, ty), cells in zip(keys, stack, strict=True):
        out[(ty - ty0) * S : (ty - ty0 + 1) * S, (tx - tx0) * S : (tx - tx0 + 1) * S] = cells
    return out


def test_a_change_costs_the_tiles_near_it_whatever_the_size_of_the_map() -> None:
    """One new hit: its flags are worked out on its tile and neighbours with their halo, and
    rule 2 reads the tiles within two tiles of those; the same on a map 16 times larger."""
    work = []
    for size in (150, 600):
        scene = Scene()
        scene.room(0, 0, size, size, every=3)
        scene.send()
        scene.hit(70, 70)
        scene.send()
        work.append(dict(scene.live.hygiene.work))
    small, large = work
    assert small == large
    halo = 2 * K + 2
    assert large["flag_tiles"] <= 4  # a hit reaches the tiles within the halo: here one or four
    assert large["flag_cells"] <= (2 * S + 2 * halo) ** 2
    assert large["ray_tiles"] <= (2 + 2 * 2) ** 2
    total_tiles = math.ceil(601 / S) ** 2
    assert large["ray_tiles"] < total_tiles / 10


def test_nothing_is_worked_out_when_no_cell_changes_class() -> None:
    scene = Scene()
    scene.room(0, 0, 60, 60)
    scene.send()
    scene.clear(30, 30)  # free space seen again: freer, still free
    assert scene.send() == {(0, 0)}
    assert scene.live.hygiene.work["flag_tiles"] == 0


def test_a_simulated_run_sends_no_lone_dot_and_no_cut_off_ray(
    room_run: list[Observation], ir_sensor: SensorGeometry
) -> None:
    """The engine on the synthetic room, looked at every 10 scans: the viewer's copy holds
    neither kind of litter by the live rules, only ever loses cells to unknown, and keeps the
    walls; the map the filter uses keeps everything."""
    engine = SlamEngine(ir_sensor, SlamSettings(particles=20, seed=3))
    client: dict[tuple[int, int], np.ndarray] = {}
    removed = {"lone": 0, "rays": 0}
    for step, observation in enumerate(room_run[:80]):
        engine.update(observation)
        if step % 10 != 9:
            continue
        for tile in engine.changed_tiles():  # as the service pulls them: per frame
            client[(tile.tx, tile.ty)] = tile.cells
        keys = sorted(client)
        shown = lay_out(keys, np.stack([client[key][::-1] for key in keys]))
        grid = engine.best_map(rebuild=False)
        raw = lay_out(keys, np.stack([display_bytes(level_tile(grid, *key)) for key in keys]))
        confirmed = lay_out(keys, np.stack([level_tile(grid, *key) >= 2.4 for key in keys]))
        occ = (shown >= OCCUPIED_FROM) & (shown != UNKNOWN)
        assert not lone_occupied(occ, K, confirmed).any()
        assert not free_rays(shown < OCCUPIED_FROM, occ, K, RAY_EXTENT_CELLS).any()
        changed = shown != raw
        assert (shown[changed] == UNKNOWN).all()
        raw_occ = (raw >= OCCUPIED_FROM) & (raw != UNKNOWN)
        assert (raw_occ & ~occ).sum() < 0.05 * raw_occ.sum()  # the walls stay
        removed["lone"] += int((raw_occ & ~occ).sum())
        removed["rays"] += int((changed & (raw < OCCUPIED_FROM)).sum())
    assert removed["lone"] > 0 and removed["rays"] > 0


def level_tile(grid: OccupancyGrid, tx: int, ty: int) -> np.ndarray:
    """The log-odds (rows up) of tile (tx, ty) of a dense grid (rows down)."""
    log_odds = grid.log_odds[::-1]
    ox, oy = round(grid.origin_xy_m[0] / RES), round(grid.origin_xy_m[1] / RES)
    out = np.zeros((S, S), dtype=np.float32)
    r0, c0 = ty * S - oy, tx * S - ox
    rows = slice(max(r0, 0), min(r0 + S, log_odds.shape[0]))
    cols = slice(max(c0, 0), min(c0 + S, log_odds.shape[1]))
    if rows.start < rows.stop and cols.start < cols.stop:
        out[rows.start - r0 : rows.stop - r0, cols.start - c0 : cols.stop - c0] = log_odds[
            rows, cols
        ]
    return out


def test_the_canvas_grows_in_every_direction() -> None:
    hygiene = LiveHygiene(RES, S)
    for tx, ty in ((0, 0), (-9, 3), (12, -7), (40, 40)):
        cells = np.full((1, S, S), 60, dtype=np.uint8)
        cells[0, 10, 10] = 200  # a lone dot
        hygiene.update([(tx, ty)], cells, np.zeros((1, S, S), dtype=bool))
    for tx, ty in ((0, 0), (-9, 3), (12, -7), (40, 40)):
        tile = hygiene.cleaned([(tx, ty)])[0]
        assert tile[10, 10] == UNKNOWN and (np.delete(tile.ravel(), 10 * S + 10) == 60).all()
