"""Writing a SLAM map and its trajectory in the formats users and tools read.

Every format exists twice: a function returning the bytes (the service serves
downloads from memory) and :func:`export_all`, which writes them all into a
directory, each file atomically (temporary file, then ``os.replace``) so a
reader never sees half a map.

All maps are in the SLAM map frame (the world frame for a simulated run, the
first pose at the origin otherwise: docs/formats.md); images are rows-down with
the map's +y up, and ``origin`` is the lower-left corner of the
lower-left pixel, as ROS map_server expects. Files:

``map.pgm`` + ``map.yaml``
    ROS map_server, trinary: 0 occupied, 254 free, 205 unknown; YAML keys
    ``image, resolution, origin, negate: 0, occupied_thresh: 0.65,
    free_thresh: 0.196, mode: trinary``.
``map.png``
    A greyscale picture: 255 * (1 - p(occupied)) where observed (white free,
    black walls), 205 where unknown.
``map.npy``
    int8 matrix, rows-down, in the convention of ROS ``nav_msgs/OccupancyGrid``:
    0 free, 100 occupied, -1 unknown (place it with map.yaml).
``map_quadtree.pickle``
    The student project's ``quads.QuadTree`` with one point per classified cell centre
    (map-frame metres), ``data`` = ``"OCCUPIED"`` or ``"FREE"``; sized from the map
    bounds because a quads tree cannot grow.
``trajectory.csv``
    ``t,x,y,theta``, one row per processed step, ``t`` as the log gave it.

Every map file is written from :func:`export_grid`: the grid with ``map_hygiene``'s rules
applied (lone occupied dots and free rays beyond the walls become unknown). The
``*_bytes`` functions and :func:`export_bytes` apply them; the in-memory helpers
(:func:`trinary_image`, :func:`map_matrix`, :func:`map_quadtree`) convert the grid they
are given as it is.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
import quads
import yaml
from PIL import Image

from backend.export.map_hygiene import clean_grid
from backend.export.quadtree_pickle import quadtree_pickle
from backend.files import write_atomic
from backend.slam.grid_map import OccupancyGrid

PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN = 0, 254, 205
NPY_OCCUPIED, NPY_FREE, NPY_UNKNOWN = 100, 0, -1
OCCUPIED, FREE = "OCCUPIED", "FREE"
QUADTREE_CAPACITY = 16
FILE_NAMES = (
    "map.pgm",
    "map.yaml",
    "map.png",
    "map.npy",
    "map_quadtree.pickle",
    "trajectory.csv",
)


def export_grid(grid: OccupancyGrid) -> OccupancyGrid:
    """The grid the map files hold: ``grid`` cleaned by ``map_hygiene`` (the same grid when
    there is nothing to remove; cleaning it again changes nothing)."""
    return clean_grid(grid)[0]


def _class_codes(
    grid: OccupancyGrid, free: int, occupied: int, unknown: int, dtype: type[np.integer]
) -> np.ndarray:
    """The grid's classes (rows-down) written as a file format's three codes."""
    classes = grid.classes()
    codes: np.ndarray = np.full(classes.shape, unknown, dtype=dtype)
    codes[classes == 0] = free
    codes[classes == 1] = occupied
    return codes


def trinary_image(grid: OccupancyGrid) -> np.ndarray:
    """uint8 rows-down: 0 occupied, 254 free, 205 unknown."""
    return _class_codes(grid, PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN, np.uint8)


def map_pgm_bytes(grid: OccupancyGrid) -> bytes:
    """Binary PGM (P5, maxval 255) of the trinary image of :func:`export_grid`."""
    return _pgm_bytes(export_grid(grid))


def _pgm_bytes(grid: OccupancyGrid) -> bytes:
    image = trinary_image(grid)
    rows, cols = image.shape
    header = f"P5\n# ev3slam map, {grid.resolution_m} m/pixel\n{cols} {rows}\n255\n"
    return header.encode("ascii") + image.tobytes()


def map_yaml_text(grid: OccupancyGrid, image_name: str = "map.pgm") -> str:
    """The ROS map_server YAML that places ``image_name`` in the SLAM map frame."""
    fields = {
        "image": image_name,
        "resolution": float(grid.resolution_m),
        "origin": [float(grid.origin_xy_m[0]), float(grid.origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }
    return yaml.safe_dump(fields, sort_keys=False, default_flow_style=None)


def map_png_bytes(grid: OccupancyGrid) -> bytes:
    """Greyscale PNG of :func:`export_grid`: white free, black occupied, grey (205) unknown."""
    return _png_bytes(export_grid(grid))


def _png_bytes(grid: OccupancyGrid) -> bytes:
    image = np.rint(255.0 * (1.0 - grid.probability())).astype(np.uint8)
    image[grid.log_odds == 0.0] = PGM_UNKNOWN
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def map_matrix(grid: OccupancyGrid) -> np.ndarray:
    """int8 rows-down: 0 free, 100 occupied, -1 unknown."""
    return _class_codes(grid, NPY_FREE, NPY_OCCUPIED, NPY_UNKNOWN, np.int8)


def grid_from_matrix(
    matrix: np.ndarray, origin_xy_m: tuple[float, float], resolution_m: float
) -> OccupancyGrid:
    """The grid of a saved ``.npy`` matrix (the inverse of :func:`map_matrix` for the classes:
    log-odds +1 occupied, -1 free, 0 unknown), to rebuild the files derived from it. A saved
    matrix is already clean: its occupied cells, at twice the threshold, count as confirmed
    for ``map_hygiene``, so that the files rebuilt from it hold exactly its cells."""
    log_odds = np.zeros(matrix.shape, dtype=np.float32)
    log_odds[matrix == NPY_OCCUPIED] = 1.0
    log_odds[matrix == NPY_FREE] = -1.0
    return OccupancyGrid(
        log_odds=log_odds,
        origin_xy_m=origin_xy_m,
        resolution_m=resolution_m,
        occupied_log_odds=0.5,
        free_log_odds=-0.5,
    )


def map_npy_bytes(grid: OccupancyGrid) -> bytes:
    """The ``.npy`` file of :func:`map_matrix` of :func:`export_grid`."""
    return _npy_bytes(export_grid(grid))


def _npy_bytes(grid: OccupancyGrid) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, map_matrix(grid), allow_pickle=False)
    return buffer.getvalue()


def map_quadtree(grid: OccupancyGrid, include_free: bool = True) -> quads.QuadTree:
    """A quads tree of the classified cell centres of ``grid`` as given, sized from the map's
    bounds: :func:`_quadtree_bytes` unpickled."""
    tree: quads.QuadTree = pickle.loads(_quadtree_bytes(grid, include_free))
    return tree


def map_quadtree_bytes(grid: OccupancyGrid, include_free: bool = True) -> bytes:
    """The pickled :func:`map_quadtree` of :func:`export_grid`."""
    return _quadtree_bytes(export_grid(grid), include_free)


def _quadtree_bytes(grid: OccupancyGrid, include_free: bool = True) -> bytes:
    """The pickle of the tree that inserting the occupied cell centres, then the free ones
    (``data=`` the class), one by one into ``quads.QuadTree`` builds, written straight from
    the grid's blocks (:mod:`backend.export.quadtree_pickle`). quads cannot grow, so the
    tree spans the whole grid."""
    classes = grid.classes()
    layers = [(OCCUPIED, classes == 1)]
    if include_free:
        layers.append((FREE, classes == 0))
    return quadtree_pickle(grid, layers, QUADTREE_CAPACITY)


def trajectory_csv_text(trajectory: np.ndarray) -> str:
    """``t,x,y,theta`` rows; floats written with repr, so values round-trip exactly."""
    lines = ["t,x,y,theta"]
    for t, x, y, theta in np.asarray(trajectory, dtype=np.float64).reshape(-1, 4).tolist():
        lines.append(f"{t!r},{x!r},{y!r},{theta!r}")
    return "\n".join(lines) + "\n"


def export_bytes(
    grid: OccupancyGrid, trajectory: np.ndarray | None = None, *, with_quadtree: bool = True
) -> dict[str, bytes]:
    """Every file's name and content, in memory: the map files of one :func:`export_grid`
    (cleaned once). ``with_quadtree=False`` leaves out ``map_quadtree.pickle``, the largest
    (about 60 bytes a classified cell)."""
    traj = grid.trajectory if trajectory is None else trajectory
    grid = export_grid(grid)
    files = {
        "map.pgm": _pgm_bytes(grid),
        "map.yaml": map_yaml_text(grid, "map.pgm").encode("utf-8"),
        "map.png": _png_bytes(grid),
        "map.npy": _npy_bytes(grid),
    }
    if with_quadtree:
        files["map_quadtree.pickle"] = _quadtree_bytes(grid)
    files["trajectory.csv"] = trajectory_csv_text(traj).encode("utf-8")
    return files


def export_all(
    grid: OccupancyGrid, out_dir: str | Path, trajectory: np.ndarray | None = None
) -> dict[str, Path]:
    """Write all files of :data:`FILE_NAMES` into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, data in export_bytes(grid, trajectory).items():
        write_atomic(out / name, data)
        written[name] = out / name
    return written
