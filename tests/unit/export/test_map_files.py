"""Exports parse back: PGM header and values, YAML keys, PNG, .npy, quads tree, trajectory CSV."""

from __future__ import annotations

import csv
import io
import pickle
from pathlib import Path

import numpy as np
import quads
import yaml
from PIL import Image

from backend.export.map_files import (
    FILE_NAMES,
    export_all,
    export_bytes,
    grid_from_matrix,
    map_npy_bytes,
    map_pgm_bytes,
    map_quadtree,
    map_quadtree_bytes,
    map_yaml_text,
    trajectory_csv_text,
)
from backend.slam.grid_map import OccupancyGrid


def small_grid() -> OccupancyGrid:
    """3 rows x 4 cols at 5 cm, origin (-0.1, -0.05): top row walls, middle free, bottom unknown."""
    log_odds = np.array(
        [[2.0, 2.0, 2.0, 0.5], [-1.0, -1.0, -1.0, -1.0], [0.0, 0.0, 0.0, -0.1]], dtype=np.float32
    )
    trajectory = np.array([[12.5, 0.0, 0.0, 0.0], [13.0000001, 0.01, -0.02, 3.1]])
    return OccupancyGrid(log_odds, (-0.1, -0.05), 0.05, 1.2, -0.35, trajectory)


def parse_pgm(data: bytes) -> tuple[int, int, int, np.ndarray]:
    tokens: list[bytes] = []
    position = 0
    while len(tokens) < 4:
        line_end = data.index(b"\n", position)
        line = data[position:line_end]
        position = line_end + 1
        if line.startswith(b"#"):
            continue
        tokens += line.split()
    magic, cols, rows, maxval = tokens
    assert magic == b"P5"
    pixels = np.frombuffer(data[position:], dtype=np.uint8)
    return int(cols), int(rows), int(maxval), pixels.reshape(int(rows), int(cols))


def test_pgm_is_trinary_rows_down() -> None:
    cols, rows, maxval, pixels = parse_pgm(map_pgm_bytes(small_grid()))
    assert (cols, rows, maxval) == (4, 3, 255)
    assert pixels.tolist() == [[0, 0, 0, 205], [254, 254, 254, 254], [205, 205, 205, 205]]


def test_yaml_has_exactly_the_map_server_keys() -> None:
    fields = yaml.safe_load(map_yaml_text(small_grid()))
    assert list(fields) == [
        "image",
        "resolution",
        "origin",
        "negate",
        "occupied_thresh",
        "free_thresh",
        "mode",
    ]
    assert fields["image"] == "map.pgm"
    assert fields["resolution"] == 0.05
    assert fields["origin"] == [-0.1, -0.05, 0.0]
    assert fields["negate"] == 0 and fields["mode"] == "trinary"
    assert fields["occupied_thresh"] == 0.65 and fields["free_thresh"] == 0.196


def test_map_server_reading_of_the_pgm_gives_back_the_classes() -> None:
    """Apply map_server's trinary rule to our pixels: p = (255 - v) / 255."""
    grid = small_grid()
    _, _, _, pixels = parse_pgm(map_pgm_bytes(grid))
    p = (255.0 - pixels) / 255.0
    ros = np.where(p > 0.65, 1, np.where(p < 0.196, 0, -1))
    np.testing.assert_array_equal(ros, grid.classes())


def test_quadtree_contains_occupied_and_free_points_with_their_labels() -> None:
    grid = small_grid()
    tree = map_quadtree(grid)
    assert isinstance(tree, quads.QuadTree)
    assert len(tree) == 3 + 4
    labels = sorted(p.data for p in tree)
    assert labels == ["FREE"] * 4 + ["OCCUPIED"] * 3
    # Top row centres: y = -0.05 + 2.5 * 0.05 = 0.075, x = -0.075, -0.025, 0.025
    top_row = tree.within_bb(quads.BoundingBox(-0.2, 0.07, 0.2, 0.08))
    assert sorted(round(p.x, 6) for p in top_row) == [-0.075, -0.025, 0.025]
    assert {p.data for p in top_row} == {"OCCUPIED"}
    first = top_row[0]
    assert (first.x, first.y) in tree
    restored = pickle.loads(pickle.dumps(tree))
    assert sorted(p.data for p in restored) == labels


def test_quadtree_holds_a_large_map_with_corner_cells() -> None:
    log_odds = np.full((120, 90), -1.0, dtype=np.float32)
    log_odds[0, 0] = log_odds[-1, -1] = log_odds[0, -1] = log_odds[-1, 0] = 3.0
    grid = OccupancyGrid(log_odds, (-2.0, 7.0), 0.01, 1.2, -0.35)
    tree = map_quadtree(grid)
    assert len(tree) == 120 * 90
    assert sum(p.data == "OCCUPIED" for p in tree) == 4


def test_trajectory_csv_header_and_exact_values() -> None:
    text = trajectory_csv_text(small_grid().trajectory)
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["t", "x", "y", "theta"]
    assert [float(v) for v in rows[2]] == [13.0000001, 0.01, -0.02, 3.1]


def test_the_map_files_are_the_documented_ones() -> None:
    """The download names are a contract (docs/formats.md); other tests refer to FILE_NAMES."""
    documented = "map.pgm map.yaml map.png map.npy map_quadtree.pickle trajectory.csv"
    assert " ".join(FILE_NAMES) == documented


def test_export_all_writes_every_file_and_they_parse(tmp_path: Path) -> None:
    grid = small_grid()
    written = export_all(grid, tmp_path / "out")
    assert sorted(written) == sorted(FILE_NAMES)
    out = tmp_path / "out"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
    assert parse_pgm((out / "map.pgm").read_bytes())[:2] == (4, 3)
    png = Image.open(out / "map.png")
    assert png.size == (4, 3) and png.mode == "L"
    pixels = np.asarray(png)
    assert pixels[0, 0] < 50 and pixels[1, 0] > 150 and pixels[2, 0] == 205
    matrix = np.load(out / "map.npy")
    assert matrix.dtype == np.int8
    assert matrix.tolist() == [[100, 100, 100, -1], [0, 0, 0, 0], [-1, -1, -1, -1]]
    with (out / "map_quadtree.pickle").open("rb") as stream:
        assert len(pickle.load(stream)) == 7
    assert (out / "trajectory.csv").read_text().startswith("t,x,y,theta\n")
    assert export_bytes(grid)["map.pgm"] == (out / "map.pgm").read_bytes()


def test_a_grid_rebuilt_from_its_npy_gives_the_same_quadtree() -> None:
    """What a crashed session's download relies on: map.npy and the YAML's origin and
    resolution are enough to make the same quads tree, byte for byte."""
    rng = np.random.default_rng(1)
    log_odds = rng.choice([-1.0, 0.0, 3.0], size=(37, 51)).astype(np.float32)
    grid = OccupancyGrid(log_odds, (-0.731, 2.118), 0.01, 1.2, -0.35)
    matrix = np.load(io.BytesIO(map_npy_bytes(grid)))
    placement = yaml.safe_load(map_yaml_text(grid))
    rebuilt = grid_from_matrix(
        matrix, (placement["origin"][0], placement["origin"][1]), placement["resolution"]
    )
    np.testing.assert_array_equal(rebuilt.classes(), grid.classes())
    assert map_quadtree_bytes(rebuilt) == map_quadtree_bytes(grid)
