"""The quads tree file written from the grid's blocks (backend/export/quadtree_pickle.py) is the
tree that inserting the points one by one builds: the same objects, floats and order, the same
answers to quads' queries, and a plain quads tree that quads' own methods work on."""

from __future__ import annotations

import gc
import io
import pickle
import pickletools
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import quads

from backend.export.map_files import (
    FREE,
    OCCUPIED,
    QUADTREE_CAPACITY,
    export_bytes,
    map_quadtree,
    map_quadtree_bytes,
)
from backend.export.quadtree_pickle import quadtree_pickle
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world
from backend.slam.grid_map import OccupancyGrid
from tests.support.maps import occupancy, room

WORLDS = sorted(path.stem for path in Path(BUNDLED_WORLDS_DIR).glob("*.yaml"))
QUADS_TYPES = (quads.Point, quads.QuadNode, quads.BoundingBox, quads.QuadTree)


def reference_tree(
    grid: OccupancyGrid, include_free: bool = True, capacity: int = QUADTREE_CAPACITY
) -> quads.QuadTree:
    """The old builder (as map_files had it): every classified cell centre inserted one by
    one, occupied first, into a square of 2^k cells from the grid's lower-left corner."""
    rows, cols = grid.shape
    side_m = grid.resolution_m * 2 ** max(1, int(np.ceil(np.log2(max(rows, cols, 1)))))
    centre = (grid.origin_xy_m[0] + side_m / 2.0, grid.origin_xy_m[1] + side_m / 2.0)
    tree = quads.QuadTree(centre, side_m, side_m, capacity=capacity)
    layers = [(OCCUPIED, grid.occupied_points_m())]
    if include_free:
        layers.append((FREE, grid.free_points_m()))
    for label, points in layers:
        for x, y in points.tolist():
            tree.insert((x, y), data=label)
    return tree


def new_tree(
    grid: OccupancyGrid, include_free: bool = True, capacity: int = QUADTREE_CAPACITY
) -> quads.QuadTree:
    classes = grid.classes()
    layers = [(OCCUPIED, classes == 1)]
    if include_free:
        layers.append((FREE, classes == 0))
    tree: quads.QuadTree = pickle.loads(quadtree_pickle(grid, layers, capacity))
    return tree


def assert_same_tree(expected: object, actual: object) -> None:
    """Object for object: the same types, the same __dict__ keys in the same order, floats
    equal to the bit, lists in the same order, the same objects shared. Pickling both gives
    the same bytes exactly when that holds (a quick check on large trees); when it does not,
    :func:`first_difference` says where."""
    if pickle.dumps(expected, protocol=5) != pickle.dumps(actual, protocol=5):
        first_difference(expected, actual, "tree")
        raise AssertionError("the trees share objects differently")


def first_difference(expected: object, actual: object, path: str) -> None:
    assert type(actual) is type(expected), path
    if isinstance(expected, float):
        assert isinstance(actual, float)
        assert actual.hex() == expected.hex(), f"{path}: {actual!r} != {expected!r}"
    elif isinstance(expected, list):
        assert isinstance(actual, list)
        assert len(actual) == len(expected), path
        for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
            first_difference(e, a, f"{path}[{i}]")
    elif isinstance(expected, QUADS_TYPES):
        assert list(vars(actual)) == list(vars(expected)), path
        for key, value in vars(expected).items():
            first_difference(value, vars(actual)[key], f"{path}.{key}")
    else:
        assert actual == expected, path


def as_tuples(points: list[quads.Point]) -> list[tuple[float, float, object]]:
    return [(p.x, p.y, p.data) for p in points]


def found(point: quads.Point | None) -> tuple[float, float, object] | None:
    return None if point is None else (point.x, point.y, point.data)


def assert_same_answers(
    expected: quads.QuadTree, actual: quads.QuadTree, grid: OccupancyGrid, rng: np.random.Generator
) -> None:
    """within_bb, nearest_neighbors and find answer alike (in the same order) for random
    boxes and places over the grid and around it, and for stored points."""
    assert len(actual) == len(expected)
    rows, cols = grid.shape
    x0, y0 = grid.origin_xy_m
    x1, y1 = x0 + cols * grid.resolution_m, y0 + rows * grid.resolution_m
    margin = 2 * grid.resolution_m
    stored = np.concatenate([grid.occupied_points_m(), grid.free_points_m()]).tolist()
    for _ in range(40):
        bx, by = rng.uniform(x0 - margin, x1), rng.uniform(y0 - margin, y1)
        w, h = rng.uniform(0.0, 0.3, size=2) * max(x1 - x0, y1 - y0) + margin
        box = quads.BoundingBox(bx, by, bx + w, by + h)
        assert as_tuples(actual.within_bb(box)) == as_tuples(expected.within_bb(box))
        # quads' nearest_neighbors walks up from the place's leaf, to the root when that
        # leaf is empty: places over the grid keep it quick on the large maps.
        place = (rng.uniform(x0, x1), rng.uniform(y0, y1))
        count = int(rng.integers(1, 25))
        assert as_tuples(actual.nearest_neighbors(place, count)) == as_tuples(
            expected.nearest_neighbors(place, count)
        )
        assert actual.find(place) is expected.find(place) is None  # not a cell centre
        if stored:
            x, y = stored[int(rng.integers(len(stored)))]
            assert found(actual.find((x, y))) == found(expected.find((x, y)))


@pytest.fixture
def no_gc() -> Iterator[None]:
    """Hundreds of thousands of small objects: the collector's passes would dominate."""
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def world_map(name: str) -> OccupancyGrid:
    """A fully explored map of a bundled world: its walls occupied, its floor free."""
    world = load_world(Path(BUNDLED_WORLDS_DIR) / f"{name}.yaml")
    log_odds = np.where(world.occupied, 2.0, -1.0).astype(np.float32)
    return OccupancyGrid(log_odds, world.origin, world.resolution_m, 1.2, -0.35)


@pytest.mark.usefixtures("no_gc")
@pytest.mark.parametrize("name", WORLDS)
def test_a_bundled_worlds_tree_is_the_one_point_by_point(name: str) -> None:
    grid = world_map(name)
    expected, actual = reference_tree(grid), new_tree(grid)
    assert_same_tree(expected, actual)
    assert actual.center is actual._root.center  # shared, as QuadTree.__init__ shares it
    assert_same_answers(expected, actual, grid, np.random.default_rng(WORLDS.index(name)))


def random_grid(rng: np.random.Generator) -> OccupancyGrid:
    """Any size from one cell, any origin and resolution; walls, free space and unknown in
    clumps of random sizes (so that the tree has dense, sparse and empty quarters)."""
    rows, cols = (int(n) for n in rng.integers(1, 90, size=2))
    coarse = rng.choice([-1.0, 0.0, 2.0], size=(rows // 8 + 1, cols // 8 + 1), p=[0.3, 0.3, 0.4])
    log_odds = np.kron(coarse, np.ones((8, 8)))[:rows, :cols]
    noise = rng.random((rows, cols)) < rng.uniform(0.0, 0.5)
    log_odds[noise] = rng.choice([-1.0, 0.0, 2.0], size=int(noise.sum()))
    origin = (float(rng.uniform(-5.0, 5.0)), float(rng.uniform(-5.0, 5.0)))
    resolution = float(rng.choice([0.01, 0.02, 0.037, 0.05, 0.1]))
    return OccupancyGrid(log_odds.astype(np.float32), origin, resolution, 1.2, -0.35)


@pytest.mark.parametrize("seed", range(40))
def test_a_random_grids_tree_is_the_one_point_by_point(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = random_grid(rng)
    include_free = seed % 4 != 3
    capacity = int(rng.choice([1, 2, 3, 4, 7, 16, 16, 16, 40]))
    expected = reference_tree(grid, include_free, capacity)
    actual = new_tree(grid, include_free, capacity)
    assert_same_tree(expected, actual)
    assert_same_answers(expected, actual, grid, rng)


@pytest.mark.parametrize(
    "log_odds",
    [
        np.zeros((0, 0)),  # no cells at all
        np.zeros((5, 7)),  # nothing classified: a root with no points
        np.full((1, 1), 2.0),
        np.full((1, 300), -1.0),  # one row, 300 columns: a deep, thin tree
        np.full((64, 64), -1.0),  # exactly 2^6 cells a side
        np.full((65, 3), 2.0),
        np.full((4, 4), -1.0),  # 16 points: exactly the capacity, the root stays a leaf
        np.full((17, 1), -1.0),  # 17: the root splits
    ],
)
def test_edge_grids(log_odds: np.ndarray) -> None:
    grid = OccupancyGrid(log_odds.astype(np.float32), (-0.25, 1.5), 0.05, 1.2, -0.35)
    assert_same_tree(reference_tree(grid), new_tree(grid))


def test_the_file_is_a_plain_quads_tree_that_quads_methods_work_on() -> None:
    """Only quads' classes in the pickle; inserting into the loaded tree (splitting its
    leaves) does what it does to the tree built point by point."""
    grid = occupancy(room(0.9, 0.6))
    data = map_quadtree_bytes(grid)

    class OnlyQuads(pickle.Unpickler):
        def find_class(self, module: str, name: str) -> type:
            assert module == "quads" and name in {"Point", "QuadNode", "BoundingBox", "QuadTree"}
            found: type = super().find_class(module, name)
            return found

    loaded = OnlyQuads(io.BytesIO(data)).load()
    pickletools.dis(data, out=io.StringIO())  # a well-formed stream: stack and memo
    expected = reference_tree(grid)
    assert_same_tree(expected, loaded)

    rng = np.random.default_rng(7)
    bb = expected._root.bounding_box
    corners = rng.integers(0, 64, size=(300, 2)) * 0.01  # cell corners: not yet in the tree
    corners[:100] = rng.integers(10, 14, size=(100, 2)) * 0.01 + rng.random((100, 2)) * 0.001
    for x, y in corners.tolist():
        assert bb.contains(quads.Point(x, y))
        if (x, y) in expected:
            continue
        assert expected.insert((x, y), data="NEW")
        assert loaded.insert((x, y), data="NEW")
    assert_same_tree(expected, loaded)
    assert loaded.find(tuple(corners[0])).data == "NEW"
    assert len(loaded) == len(expected) > len(pickle.loads(data))
    with pytest.raises(ValueError):
        loaded.insert((bb.max_x + 1.0, 0.0))  # quads still cannot grow
    assert_same_tree(loaded, pickle.loads(pickle.dumps(loaded)))


def test_map_files_writes_this_tree_for_occupied_only_too() -> None:
    grid = occupancy(room())
    assert_same_tree(reference_tree(grid), map_quadtree(grid))
    assert_same_tree(reference_tree(grid, include_free=False), map_quadtree(grid, False))
    files = export_bytes(grid)
    assert files["map_quadtree.pickle"] == map_quadtree_bytes(grid)


def test_capacity_and_labels_are_checked() -> None:
    grid = occupancy(room())
    with pytest.raises(ValueError, match="capacity"):
        quadtree_pickle(grid, [(OCCUPIED, grid.classes() == 1)], 0)
    # A long label is written as BINUNICODE, not SHORT_BINUNICODE.
    label = "L" * 300
    tree = pickle.loads(quadtree_pickle(grid, [(label, grid.classes() == 1)], 16))
    assert {p.data for p in tree} == {label}


@pytest.mark.usefixtures("no_gc")
def test_a_large_world_builds_in_a_fraction_of_a_second() -> None:
    """A loose guard against going back to a per-point loop (that took seconds on the large
    maze's 543,789 points); the measured time is tens of milliseconds."""
    grid = world_map("large_maze")
    classes = grid.classes()
    layers = [(OCCUPIED, classes == 1), (FREE, classes == 0)]
    times = []
    for _ in range(3):
        start = time.perf_counter()
        data = quadtree_pickle(grid, layers, QUADTREE_CAPACITY)
        times.append(time.perf_counter() - start)
    assert min(times) < 1.0
    assert len(pickle.loads(data)) == int(np.count_nonzero(classes >= 0))


def test_the_comparison_sees_an_order_a_bit_or_a_sharing_that_differs() -> None:
    """The check the tests above rely on: any difference fails it."""
    grid = occupancy(room(0.3, 0.2))
    expected = reference_tree(grid)
    leaf = next(node for node in nodes(expected._root) if len(node.points) > 1)
    changes = [
        lambda tree: tree.find((leaf.points[0].x, leaf.points[0].y)).__setattr__("data", "CHANGED"),
        lambda tree: find_leaf(tree, leaf).points.reverse(),
        lambda tree: find_leaf(tree, leaf).center.__setattr__(
            "x", np.nextafter(leaf.center.x, np.inf).item()
        ),
        lambda tree: tree.__setattr__("center", quads.Point(tree.center.x, tree.center.y)),
    ]
    for change in changes:
        actual = new_tree(grid)
        assert_same_tree(expected, actual)
        change(actual)
        with pytest.raises(AssertionError):
            assert_same_tree(expected, actual)


def nodes(node: quads.QuadNode) -> Iterator[quads.QuadNode]:
    yield node
    for child in (node.ul, node.ur, node.ll, node.lr):
        if child is not None:
            yield from nodes(child)


def find_leaf(tree: quads.QuadTree, like: quads.QuadNode) -> quads.QuadNode:
    return next(
        n for n in nodes(tree._root) if n.bounding_box.__dict__ == like.bounding_box.__dict__
    )
