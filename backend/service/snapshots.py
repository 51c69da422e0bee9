"""A session's map snapshot: the offline runner's export files, a zip of all of them, the stats.

The formats belong to ``backend.export.map_files`` (the same bytes the offline
runner writes); this module adds the zip, ``stats.json``, the run's figures step by step
(``history.json``, see ``stats_history``; not a download), the download media types, and
writes them so that a crash mid-snapshot leaves whole files behind.
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from backend.export.map_files import FILE_NAMES, export_bytes, grid_from_matrix, map_quadtree_bytes
from backend.files import write_atomic
from backend.service.stats_history import HISTORY_FILE, StatsHistory
from backend.slam.grid_map import OccupancyGrid

MAP_FILES = FILE_NAMES
MEDIA_TYPES = {
    "map.pgm": "image/x-portable-graymap",
    "map.yaml": "application/yaml",
    "map.png": "image/png",
    "map.npy": "application/octet-stream",
    "map_quadtree.pickle": "application/octet-stream",
    "trajectory.csv": "text/csv",
    "log.jsonl": "application/jsonl",
    "map.zip": "application/zip",
}
ZIP_TIME = (2024, 1, 1, 0, 0, 0)  # fixed, so that equal maps give byte-identical zips
QUADTREE_FILE = "map_quadtree.pickle"
ZIP_FILE = "map.zip"
STATS_FILE = "stats.json"


def write_snapshot(
    folder: Path,
    grid: OccupancyGrid,
    stats: dict[str, Any],
    *,
    with_quadtree: bool,
    history: StatsHistory | None = None,
) -> float:
    """Write the map's downloads, their zip and ``stats`` (JSON-safe) into ``folder``, each
    file atomic; returns the time it was saved, which ``stats.json`` holds as ``saved_at``.

    Without the quads tree (see :func:`export_files`), one left by an earlier snapshot
    is removed: no file may be older than the others. ``history`` (the live view's) is
    written as ``history.json`` up to the step ``stats`` describes (a running session may
    have stepped on since the snapshot was read), whose row takes the figures of ``stats``
    if no later step has come (they can differ from the step's own: the map redrawn when a
    run pauses or ends); a rebuilt run first takes back what the file saved before had
    (:meth:`StatsHistory.adopt_saved`).
    """
    files = export_files(grid, with_quadtree=with_quadtree)
    if not with_quadtree:
        (folder / QUADTREE_FILE).unlink(missing_ok=True)
    for name, data in files.items():
        write_atomic(folder / name, data)
    write_atomic(folder / ZIP_FILE, zip_files(files))
    if history is not None:
        history.adopt_saved(folder)
        steps = stats.get("steps")
        until = steps - 1 if isinstance(steps, int) else None
        if until is not None:
            history.record(until, stats)  # its newest row: what stats.json says (if still newest)
        write_atomic(folder / HISTORY_FILE, history.to_json(until=until))
    saved_at = time.time()
    write_atomic(
        folder / STATS_FILE, json.dumps({**stats, "saved_at": saved_at}, indent=1).encode()
    )
    return saved_at


def restore_quadtree(folder: Path) -> bool:
    """Write the ``quads`` tree of a snapshot saved without one, from its ``map.npy`` and
    ``map.yaml`` (the tree holds exactly the matrix's classified cells); whether it is there.

    Periodic snapshots of a running session leave the tree out, so after a crash the last
    snapshot has none; it is made when first downloaded instead of being missing."""
    tree = folder / QUADTREE_FILE
    if tree.is_file():
        return True
    matrix_file, yaml_file = folder / "map.npy", folder / "map.yaml"
    if not (matrix_file.is_file() and yaml_file.is_file()):
        return False
    placement = yaml.safe_load(yaml_file.read_text())
    grid = grid_from_matrix(
        np.load(matrix_file, allow_pickle=False),
        (float(placement["origin"][0]), float(placement["origin"][1])),
        float(placement["resolution"]),
    )
    write_atomic(tree, map_quadtree_bytes(grid))
    return True


def export_files(grid: OccupancyGrid, *, with_quadtree: bool = True) -> dict[str, bytes]:
    """Every map download for one grid, by file name.

    The ``quads`` tree is written straight from the grid's blocks (milliseconds) but is
    large, about 60 bytes a classified cell (33 MB for the 8.5 x 6.4 m maze); periodic
    snapshots of a running session leave it out (``with_quadtree=False``).
    """
    return export_bytes(grid, with_quadtree=with_quadtree)


def zip_files(files: dict[str, bytes]) -> bytes:
    """One archive of the downloads."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, files[name])
    return buffer.getvalue()
