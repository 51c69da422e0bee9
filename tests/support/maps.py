"""Hand-made maps and world images for tests: a room of classes for the planners, and a
room as a PNG for uploads (import as ``tests.support.maps``)."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from backend.explore.grid_view import FREE, OCCUPIED
from backend.slam.grid_map import OccupancyGrid

RES = 0.01  # the SLAM map's cell, metres


def occupancy(classes: np.ndarray) -> OccupancyGrid:
    """A SLAM map with these classes (1 cm, rows-down, origin at the lower-left corner)."""
    log_odds = np.where(classes == OCCUPIED, 2.0, np.where(classes == FREE, -1.0, 0.0))
    return OccupancyGrid(log_odds.astype(np.float32), (0.0, 0.0), RES, 1.2, -0.35)


def room(width_m: float = 1.2, height_m: float = 0.8) -> np.ndarray:
    """The classes of a walled room, free inside."""
    classes = np.full((round(height_m / RES), round(width_m / RES)), FREE, dtype=np.int8)
    classes[[0, -1], :] = OCCUPIED
    classes[:, [0, -1]] = OCCUPIED
    return classes


def room_png(width_px: int = 120, height_px: int = 90, wall_px: int = 1) -> bytes:
    """A world image: white floor inside a black wall ``wall_px`` thick."""
    image = Image.new("L", (width_px, height_px), 0)
    image.paste(255, (wall_px, wall_px, width_px - wall_px, height_px - wall_px))
    buffer = io.BytesIO()
    image.save(buffer, "PNG")
    return buffer.getvalue()
