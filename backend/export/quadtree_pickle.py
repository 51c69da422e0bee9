"""The pickle of a ``quads.QuadTree`` of a grid's cell centres, written from the grid's blocks.

Inserting the points one by one (quads' recursive ``insert``, pure Python) and then running
``pickle.dumps`` over the tree costs about 10 µs a point: seconds for a mapped maze. This
module writes the same file with numpy instead, from two facts about quads 1.1:

* The tree's shape depends only on how many points each square holds: a node splits into
  its four quarters (``ul, ur, ll, lr``, all four created) exactly when more than
  ``capacity`` points fall into it, and a leaf's ``points`` list keeps the insertion order.
  With the tree sized to 2^k cells from the grid's lower-left corner (:func:`tree_side_m`),
  every split line falls on a cell edge, so the tree's squares are aligned blocks of the
  grid, and a pyramid of block counts gives the whole shape.
* A quads object pickles as its class and its ``__dict__``, in ``__init__``'s key order.
  Every record of a node (with its bounding box) or of a point then has one fixed layout in
  which only floats and memo references differ: each kind is a numpy array of records
  (a structured dtype over the output buffer), filled a cache-sized chunk at a time.

The stream (protocol 4) first memoises the four quads classes, the attribute names and the
labels; then writes the leaves, then the inner nodes deepest first (each refers to its
children by memo index; each memoises its centre, its ``points`` list and itself); then the
points, each appended to its leaf's list, in insertion order; then the tree. ``pickle.load``
gives back a plain ``quads.QuadTree`` equal, object for object and float for float, to the
one the insert loop builds (tests/unit/export/test_quadtree_pickle.py compares them), and
quads' own methods (``insert`` included) work on it.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from backend.slam.grid_map import OccupancyGrid

# Pickle opcodes (Lib/pickletools.py).
PROTO_4 = b"\x80\x04"
MARK, STOP, POP, POP_MARK = b"(", b".", b"0", b"1"
EMPTY_TUPLE, EMPTY_DICT, EMPTY_LIST, NONE = b")", b"}", b"]", b"N"
NEWOBJ, BUILD, SETITEMS, APPEND = b"\x81", b"b", b"u", b"a"
STACK_GLOBAL, MEMOIZE, BINGET, LONG_BINGET = b"\x93", b"\x94", b"h", b"j"
BINFLOAT, BININT1, BININT = b"G", b"K", b"J"
SHORT_BINUNICODE, BINUNICODE = b"\x8c", b"X"

CLASSES = ("Point", "QuadNode", "BoundingBox", "QuadTree")
# Attribute names in the order quads' __init__ methods set them: the order of every __dict__.
POINT_KEYS = ("x", "y", "data")
NODE_KEYS = ("center", "width", "height", "points", "ul", "ur", "ll", "lr", "capacity")
BOX_KEYS = ("min_x", "min_y", "max_x", "max_y", "width", "height", "half_width", "half_height")
TREE_KEYS = ("width", "height", "center", "_root")
KEYS = tuple(dict.fromkeys((*POINT_KEYS, *NODE_KEYS, "bounding_box", *BOX_KEYS, *TREE_KEYS)))
QUARTERS = ("ul", "ur", "ll", "lr")
# Each node memoises three objects, in this order: its centre, its points list, itself.
CENTRE, POINTS, NODE = 0, 1, 2
MEMO_PER_NODE = 3
CHUNK_BYTES = 1 << 18


def tree_levels(rows: int, cols: int) -> int:
    """k: the tree spans 2^k x 2^k cells, the smallest power of two (at least 2) holding the grid."""
    return max(1, int(np.ceil(np.log2(max(rows, cols, 1)))))


def tree_side_m(grid: OccupancyGrid) -> float:
    """The side of the (square) tree: 2^k cells from the grid's lower-left corner. Every split
    line then falls on a cell edge, half a cell from any point, so float rounding in quads'
    child bounds can never put a point outside the child that receives it."""
    return grid.resolution_m * 2 ** tree_levels(*grid.shape)


def quadtree_pickle(
    grid: OccupancyGrid, layers: Sequence[tuple[str, np.ndarray]], capacity: int
) -> bytes:
    """The pickle of ``quads.QuadTree(centre, side, side, capacity=capacity)`` (the square of
    :func:`tree_side_m` from the grid's lower-left corner) after inserting, layer after layer,
    the centre of every cell of the layer's mask (rows-down, in ``np.nonzero`` order) with
    ``data=label``. The masks must not share cells."""
    if not 1 <= capacity < 2**31:
        raise ValueError(f"capacity must be a positive int32, not {capacity}")
    rows, cols = grid.shape
    k = tree_levels(rows, cols)
    side_m = tree_side_m(grid)
    centre = (
        float(grid.origin_xy_m[0] + side_m / 2.0),
        float(grid.origin_xy_m[1] + side_m / 2.0),
    )
    masks = [np.asarray(mask, dtype=bool) for _, mask in layers]
    memo, header = _header([label for label, _ in layers])
    shape = _shape(_block_counts(masks, rows, cols, k, capacity), capacity)

    leaf_template = _node_template(memo, capacity, leaf=True)
    inner_template = _node_template(memo, capacity, leaf=False)
    point_template = _point_template(memo)
    n_points = [int(np.count_nonzero(mask)) for mask in masks]
    sections = [
        (leaf_template, len(shape.leaves.x)),
        (inner_template, len(shape.inner.x)),
        (point_template, sum(n_points)),
    ]
    root = shape.n_nodes - 1  # the last inner node, or the only leaf
    tail = _tree_record(memo, side_m, _memo(memo, root, CENTRE), _memo(memo, root, NODE))
    out = np.empty(len(header) + sum(t.size * n for t, n in sections) + len(tail), np.uint8)
    out[: len(header)] = np.frombuffer(header, np.uint8)
    out[len(out) - len(tail) :] = np.frombuffer(tail, np.uint8)
    offset = len(header)
    records = []
    for template, n in sections:
        records.append(template.records(out, offset, n))
        offset += template.size * n
    leaves, inner, points = records
    leaf_template.write(leaves, _node_floats(shape.leaves, side_m, centre))
    inner_fields = _node_floats(shape.inner, side_m, centre)
    for quarter, children in zip(QUARTERS, shape.children.T, strict=True):
        inner_fields[quarter] = _memo(memo, children, NODE)
    inner_template.write(inner, inner_fields)
    _write_points(point_template, points, grid, masks, memo, shape, k)
    return out.tobytes()


def _memo(memo: dict[str, int], node: np.ndarray | int, which: int) -> np.ndarray:
    """The memo index of a node's centre, points list or itself (nodes numbered as written)."""
    return len(memo) + MEMO_PER_NODE * np.asarray(node, dtype=np.int64) + which


# ----------------------------------------------------------------------------- the shape


@dataclass
class _Blocks:
    """Nodes as blocks: depth, block column and block row (y up) in their level's grid."""

    depth: np.ndarray
    x: np.ndarray
    y: np.ndarray


@dataclass
class _Shape:
    """The tree's nodes, numbered in the order of the stream: the leaves (by depth, then
    row-major in their level), then the inner nodes (deepest first, so that each one's
    children come before it)."""

    leaves: _Blocks
    inner: _Blocks
    children: np.ndarray  # (inner, 4): node numbers of ul, ur, ll, lr
    leaf_image: np.ndarray  # the leaf number of every block at depth ``depth`` (y up)
    depth: int

    @property
    def n_nodes(self) -> int:
        return len(self.leaves.x) + len(self.inner.x)


def _block_counts(
    masks: list[np.ndarray], rows: int, cols: int, k: int, capacity: int
) -> list[np.ndarray]:
    """Points per block at each depth, y up: ``counts[d]`` is 2^d x 2^d. Blocks of at most
    ``capacity`` cells never split, so the pyramid starts from those and ends there."""
    m = 0
    while m < k and 4 ** (m + 1) <= capacity:
        m += 1
    b = 2**m  # the side of the smallest blocks that can split, halved
    cells = np.zeros((-(-rows // b) * b, -(-cols // b) * b), dtype=np.int32)
    for mask in masks:
        cells[:rows, :cols] += mask[::-1]
    by_rows = cells[0::b].copy()
    for i in range(1, b):
        by_rows += cells[i::b]
    blocks = by_rows[:, 0::b].copy()
    for j in range(1, b):
        blocks += by_rows[:, j::b]
    top = np.zeros((2 ** (k - m), 2 ** (k - m)), dtype=np.int32)
    top[: blocks.shape[0], : blocks.shape[1]] = blocks
    counts = [top]
    while counts[-1].shape[0] > 1:
        half = counts[-1].shape[0] // 2
        counts.append(counts[-1].reshape(half, 2, half, 2).sum(axis=(1, 3)))
    return counts[::-1]


def _shape(counts: list[np.ndarray], capacity: int) -> _Shape:
    """The nodes: a block at depth d is a node if it is the root or its parent split, and it
    splits when it holds more than ``capacity`` points."""
    exists = np.ones((1, 1), dtype=bool)
    leaves: list[tuple[np.ndarray, np.ndarray]] = []
    splits: list[tuple[np.ndarray, np.ndarray]] = []
    numbers: list[np.ndarray] = []  # per depth: the node number of each block, -1 if none
    leaf_image = np.full((1, 1), -1, dtype=np.int64)
    n_leaves = 0
    for depth, count in enumerate(counts):
        split = count > capacity
        ys, xs = np.nonzero(exists & ~split)
        number = np.full(split.shape, -1, dtype=np.int64)
        number[ys, xs] = np.arange(n_leaves, n_leaves + len(xs))
        if depth:
            leaf_image = leaf_image.repeat(2, axis=0).repeat(2, axis=1)
        leaf_image[ys, xs] = number[ys, xs]
        n_leaves += len(xs)
        leaves.append((ys, xs))
        numbers.append(number)
        if not split.any():
            break
        split_ys, split_xs = np.nonzero(split)
        splits.append((split_ys, split_xs))
        exists = split.repeat(2, axis=0).repeat(2, axis=1)
    last = len(leaves) - 1

    n = n_leaves
    inner_order = list(range(len(splits) - 1, -1, -1))
    children = []
    for d in inner_order:
        ys, xs = splits[d]
        numbers[d][ys, xs] = np.arange(n, n + len(xs))
        n += len(xs)
        below = numbers[d + 1]  # y up: the upper half is the odd row
        children.append(
            np.stack(
                [
                    below[2 * ys + 1, 2 * xs],
                    below[2 * ys + 1, 2 * xs + 1],
                    below[2 * ys, 2 * xs],
                    below[2 * ys, 2 * xs + 1],
                ],
                axis=1,
            )
        )
    return _Shape(
        leaves=_blocks(range(len(leaves)), leaves),
        inner=_blocks(inner_order, [splits[d] for d in inner_order]),
        children=np.concatenate(children) if children else np.zeros((0, 4), np.int64),
        leaf_image=leaf_image,
        depth=last,
    )


def _blocks(depths: Sequence[int], where: list[tuple[np.ndarray, np.ndarray]]) -> _Blocks:
    empty = np.zeros(0, dtype=np.int64)
    return _Blocks(
        depth=np.concatenate(
            [empty] + [np.full(len(xs), d) for d, (_, xs) in zip(depths, where, strict=True)]
        ),
        x=np.concatenate([empty] + [xs for _, xs in where]),
        y=np.concatenate([empty] + [ys for ys, _ in where]),
    )


# ----------------------------------------------------------------------------- the floats


def _node_floats(
    blocks: _Blocks, side_m: float, centre: tuple[float, float]
) -> dict[str, np.ndarray]:
    """The nodes' floats, computed as quads computes them: a child's centre is its parent's
    minus or plus half of half the parent's width, the width halves, and the bounding box
    (with its own width, half width and "centre") comes from the centre and width."""
    depth = int(blocks.depth.max()) if len(blocks.depth) else 0
    centres_x, centres_y = [np.array([centre[0]])], [np.array([centre[1]])]
    widths = [side_m]
    for _ in range(depth):
        quarter = widths[-1] / 2 / 2
        for centres in (centres_x, centres_y):  # the lower / left child first (block 2j)
            parent = centres[-1]
            centres.append(np.stack([parent - quarter, parent + quarter], axis=1).ravel())
        widths.append(widths[-1] / 2)
    cx = np.empty(len(blocks.x))
    cy = np.empty(len(blocks.x))
    for d in range(depth + 1):
        at = blocks.depth == d
        cx[at] = centres_x[d][blocks.x[at]]
        cy[at] = centres_y[d][blocks.y[at]]
    width = np.asarray(widths)[blocks.depth]
    half = width / 2
    min_x, max_x, min_y, max_y = cx - half, cx + half, cy - half, cy + half
    box_width, box_height = max_x - min_x, max_y - min_y
    return {
        "cx": cx,
        "cy": cy,
        "width": width,
        "height": width,
        "min_x": min_x,
        "min_y": min_y,
        "max_x": max_x,
        "max_y": max_y,
        "box_width": box_width,
        "box_height": box_height,
        "half_width": box_width / 2,
        "half_height": box_height / 2,
        "box_cx": box_width / 2,
        "box_cy": box_height / 2,
    }


def _write_points(
    template: _Template,
    records: np.ndarray,
    grid: OccupancyGrid,
    masks: list[np.ndarray],
    memo: dict[str, int],
    shape: _Shape,
    k: int,
) -> None:
    """Points in insertion order: layer after layer, each mask's cells row by row (the order
    of ``np.nonzero``), at the centres ``OccupancyGrid.cell_centres_m`` gives, each appended
    to its leaf's list. Boolean indexing of per-cell images keeps that order; a band of rows
    at a time keeps the records being written in the cache."""
    rows, cols = grid.shape
    x_of_col = grid.origin_xy_m[0] + (np.arange(cols) + 0.5) * grid.resolution_m
    y_of_row = grid.origin_xy_m[1] + (rows - 1 - np.arange(rows) + 0.5) * grid.resolution_m
    x = np.broadcast_to(x_of_col[None, :], (rows, cols))
    y = np.broadcast_to(y_of_row[:, None], (rows, cols))
    block = 2 ** (k - shape.depth)  # cells per leaf-image block, along each axis
    lists = _memo(memo, shape.leaf_image, POINTS).astype(np.uint32)
    lists = lists[: -(-rows // block), : -(-cols // block)]
    list_of_cell = lists.repeat(block, axis=0).repeat(block, axis=1)[:rows, :cols][::-1]
    band = max(1, template.chunk // max(cols, 1))
    start = 0
    for i, mask in enumerate(masks):
        for top in range(0, rows, band):
            cells = mask[top : top + band]
            n = int(np.count_nonzero(cells))
            fields = {
                "list": list_of_cell[top : top + band][cells],
                "x": x[top : top + band][cells],
                "y": y[top : top + band][cells],
                "label": memo[f"label:{i}"],
            }
            template.write(records[start : start + n], fields)
            start += n


# ----------------------------------------------------------------------------- the stream


def _text(value: str) -> bytes:
    raw = value.encode("utf-8")
    if len(raw) < 256:
        return SHORT_BINUNICODE + bytes([len(raw)]) + raw
    return BINUNICODE + struct.pack("<I", len(raw)) + raw


def _int(value: int) -> bytes:
    return BININT1 + bytes([value]) if value < 256 else BININT + struct.pack("<i", value)


def _header(labels: Sequence[str]) -> tuple[dict[str, int], bytes]:
    """Memoise the classes (``class:Point``, ...), the attribute names (``key:x``, ...) and
    the labels (``label:0``, ...), leaving the stack empty."""
    memo: dict[str, int] = {}
    out = bytearray(PROTO_4 + MARK)
    for name in CLASSES:
        out += _text("quads") + _text(name) + STACK_GLOBAL + MEMOIZE
        memo[f"class:{name}"] = len(memo)
    for key in KEYS:
        out += _text(key) + MEMOIZE
        memo[f"key:{key}"] = len(memo)
    for i, label in enumerate(labels):
        out += _text(label) + MEMOIZE
        memo[f"label:{i}"] = len(memo)
    if len(memo) > 256:
        raise ValueError("too many labels")  # BINGET takes a one-byte memo index
    return memo, bytes(out + POP_MARK)


class _Template:
    """A record of fixed layout: opcodes with named holes, read and written as the fields of
    a numpy structured dtype (floats big-endian as BINFLOAT wants, memo indices little-endian)."""

    def __init__(self, memo: dict[str, int]) -> None:
        self.memo = memo
        self.raw = bytearray()
        self.fields: dict[str, tuple[str, int]] = {}
        self._tile: np.ndarray | None = None

    @property
    def size(self) -> int:
        return len(self.raw)

    def op(self, raw: bytes) -> _Template:
        self.raw += raw
        return self

    def get(self, name: str) -> _Template:
        return self.op(BINGET + bytes([self.memo[name]]))

    def hole(self, field: str, opcode: bytes, dtype: str) -> _Template:
        self.op(opcode)
        self.fields[field] = (dtype, len(self.raw))
        return self.op(bytes(np.dtype(dtype).itemsize))

    def float(self, key: str, field: str) -> _Template:
        """``key: <float>`` in a state dict."""
        return self.get(f"key:{key}").hole(field, BINFLOAT, ">f8")

    def new(self, cls: str) -> _Template:
        """Push a new, empty instance of a quads class and open its state dict."""
        return self.get(f"class:{cls}").op(EMPTY_TUPLE + NEWOBJ + EMPTY_DICT + MARK)

    def point(self, x: str, y: str, label: str | None = None) -> _Template:
        self.new("Point").float("x", x).float("y", y).get("key:data")
        if label is None:
            self.op(NONE)
        else:
            self.hole(label, BINGET, "u1")
        return self.op(SETITEMS + BUILD)

    @property
    def chunk(self) -> int:
        """Records written at a time: about 256 kB, so that they stay in the cache while
        each field goes in."""
        return max(1, CHUNK_BYTES // self.size)

    def records(self, out: np.ndarray, offset: int, n: int) -> np.ndarray:
        """``n`` records at ``out[offset:]`` (bytes), as a structured array."""
        names = list(self.fields)
        dtype = np.dtype(
            {
                "names": names,
                "formats": [self.fields[f][0] for f in names],
                "offsets": [self.fields[f][1] for f in names],
                "itemsize": self.size,
            }
        )
        return out[offset : offset + n * self.size].view(dtype)

    def write(self, records: np.ndarray, fields: Mapping[str, np.ndarray | int]) -> None:
        """The template into each record, then the fields' values, a chunk at a time."""
        if self._tile is None:
            self._tile = np.frombuffer(bytes(self.raw) * self.chunk, dtype=np.uint8)
        for start in range(0, len(records), self.chunk):
            part = records[start : start + self.chunk]
            part.view(np.uint8)[:] = self._tile[: len(part) * self.size]
            for name, values in fields.items():
                part[name] = (
                    values if isinstance(values, int) else values[start : start + self.chunk]
                )


def _node_template(memo: dict[str, int], capacity: int, leaf: bool) -> _Template:
    t = _Template(memo).new("QuadNode")
    t.get("key:center").point("cx", "cy").op(MEMOIZE)
    t.float("width", "width").float("height", "height")
    t.get("key:points").op(EMPTY_LIST + MEMOIZE)
    for quarter in QUARTERS:
        t.get(f"key:{quarter}")
        if leaf:
            t.op(NONE)
        else:
            t.hole(quarter, LONG_BINGET, "<u4")
    t.get("key:capacity").op(_int(capacity))
    t.get("key:bounding_box").new("BoundingBox")
    for key in ("min_x", "min_y", "max_x", "max_y"):
        t.float(key, key)
    t.float("width", "box_width").float("height", "box_height")
    t.float("half_width", "half_width").float("half_height", "half_height")
    t.get("key:center").point("box_cx", "box_cy").op(SETITEMS + BUILD)  # the box
    return t.op(SETITEMS + BUILD + MEMOIZE + POP)  # the node: built, memoised, off the stack


def _point_template(memo: dict[str, int]) -> _Template:
    """Push the leaf's list, build the point, append it, pop the list."""
    t = _Template(memo).hole("list", LONG_BINGET, "<u4")
    return t.point("x", "y", "label").op(APPEND + POP)


def _tree_record(
    memo: dict[str, int], side_m: float, root_centre: np.ndarray, root: np.ndarray
) -> bytes:
    t = _Template(memo).new("QuadTree")
    t.get("key:width").op(BINFLOAT + struct.pack(">d", side_m))
    t.get("key:height").op(BINFLOAT + struct.pack(">d", side_m))
    t.get("key:center").op(LONG_BINGET + struct.pack("<I", int(root_centre)))
    t.get("key:_root").op(LONG_BINGET + struct.pack("<I", int(root)))
    return bytes(t.op(SETITEMS + BUILD + STOP).raw)
