"""A map from a simulated session overlays its world image: upload a maze with an oblique
start pose, map it, download map.pgm + map.yaml and lay each occupied cell on the image."""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
import yaml
from PIL import Image
from playwright.sync_api import Page, expect
from scipy import ndimage

from backend.sim.coverage import reachable_floor
from backend.sim.world import World
from backend.slam.geometry import RobotGeometry
from backend.slam.pose import Pose

if TYPE_CHECKING:  # the fixture's class, for the annotations (conftest is not importable)
    from tests.e2e.conftest import Dashboard

pytestmark = pytest.mark.e2e

MAZE = Path(__file__).resolve().parents[2] / "sim_worlds" / "labyrinth.png"
START_PX = (25.5, 25.5)  # from the image's lower-left corner: (0.255, 0.255) m at 1 cm per pixel
HEADING_DEG = 30  # oblique: a map in the frame of the first pose would lie turned on the image
NEAR_WALL_M = 0.03


def download(page: Page, test_id: str, folder: Path) -> bytes:
    with page.expect_download() as info:
        page.get_by_test_id(test_id).click()
    path = folder / info.value.suggested_filename
    info.value.save_as(path)
    return path.read_bytes()


def share_near_walls(points_m: np.ndarray, world: World) -> float:
    """Share of world points within NEAR_WALL_M of a wall pixel of the image."""
    distance_m = ndimage.distance_transform_edt(~world.occupied) * world.resolution_m
    rows, cols = world.cell_of(points_m[:, 0], points_m[:, 1])
    inside = (rows >= 0) & (rows < world.rows) & (cols >= 0) & (cols < world.cols)
    near = np.zeros(len(points_m), dtype=bool)
    near[inside] = distance_m[rows[inside], cols[inside]] <= NEAR_WALL_M
    return float(near.mean())


def turned(points_m: np.ndarray, angle_rad: float, about: np.ndarray) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    d = points_m - about
    return about + np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])


def test_the_downloaded_map_lies_on_the_uploaded_image(
    dashboard: Dashboard, tmp_path: Path, page_errors: list[str], screenshot: Callable[[str], Path]
) -> None:
    page = dashboard.page
    image_bytes = MAZE.read_bytes()
    page.locator("#upload-panel summary").click()
    page.get_by_test_id("world-upload").set_input_files(
        {"name": "e2e-overlay.png", "mimeType": "image/png", "buffer": image_bytes}
    )
    preview = page.locator("#upload-preview")
    expect(preview).to_be_visible()
    box = preview.bounding_box()
    assert box is not None
    width_px, height_px = Image.open(io.BytesIO(image_bytes)).size
    scale = box["width"] / width_px
    x0 = box["x"] + START_PX[0] * scale
    y0 = box["y"] + (height_px - START_PX[1]) * scale
    page.mouse.move(x0, y0)
    page.mouse.down()
    heading = math.radians(HEADING_DEG)
    page.mouse.move(x0 + 60 * math.cos(heading), y0 - 60 * math.sin(heading), steps=4)
    page.mouse.up()
    expect(page.locator("#start-hint")).to_contain_text(f"heading {HEADING_DEG}°")
    page.locator("#upload-submit").click()
    expect(page.locator('[data-testid="world-gallery"] .world-card.selected')).to_contain_text(
        "e2e-overlay"
    )

    dashboard.configure(policy="wall-follow", max_steps=150, speed="0")
    page.get_by_test_id("start").click()
    dashboard.wait_for("h.state === 'finished'", timeout_ms=60_000)
    dashboard.wait_for("h.framesDrawn > 0")
    screenshot("mapped")
    session = page.request.get(f"/api/sessions/{dashboard.hook('sessionId')}").json()
    info = page.request.get(f"/api/worlds/{session['world_id']}").json()
    start = Pose(*info["start"])
    assert start.theta == pytest.approx(heading, abs=0.01)

    # The uploaded image as the test reads it: dark pixels are walls.
    walls = np.asarray(Image.open(io.BytesIO(image_bytes)).convert("L")) < 128
    world = World(walls, info["resolution_m"], tuple(info["origin"]), start)

    page.get_by_test_id("download-menu").locator("summary").click()
    cells = np.asarray(Image.open(io.BytesIO(download(page, "download-pgm", tmp_path))))
    placement = yaml.safe_load(download(page, "download-yaml", tmp_path))
    x_m, y_m, yaw = placement["origin"]
    res = placement["resolution"]
    assert yaw == 0.0 and res == pytest.approx(world.resolution_m)
    rows, cols = np.nonzero(cells == 0)
    occupied = np.column_stack(
        [x_m + (cols + 0.5) * res, y_m + (cells.shape[0] - 1 - rows + 0.5) * res]
    )
    assert len(occupied) > 300, f"only {len(occupied)} occupied cells"
    on_walls = share_near_walls(occupied, world)
    # Most: the filter's own errors put some cells beside the walls (0.8-1.0 in such runs).
    assert on_walls > 0.8, f"only {on_walls:.0%} of the occupied cells lie on the image's walls"
    # Orientation: the same cells mirrored, turned by the start heading (the map in the frame
    # of the first pose) or by a quarter turn miss the walls.
    centre = occupied.mean(axis=0)
    here = np.array([start.x, start.y])
    wrong = {
        "mirrored left to right": np.column_stack([2 * centre[0] - occupied[:, 0], occupied[:, 1]]),
        "mirrored top to bottom": np.column_stack([occupied[:, 0], 2 * centre[1] - occupied[:, 1]]),
        "in the first pose's frame": turned(occupied, -start.theta, here) - here,
        "a quarter turn": turned(occupied, math.pi / 2, centre),
        "turned by 10°": turned(occupied, math.radians(10), centre),
    }
    for name, points in wrong.items():
        share = share_near_walls(points, world)
        assert share < on_walls - 0.3, f"{name}: {share:.0%} on the walls, {on_walls:.0%} right"

    trajectory = download(page, "download-trajectory", tmp_path).decode().splitlines()
    first = [float(v) for v in trajectory[1].split(",")[1:]]
    np.testing.assert_allclose(first, list(start), atol=1e-6)
    # The dashboard draws in the same frame: the estimate and the truth agree, in the image.
    pose, truth = dashboard.hook("pose"), dashboard.hook("truth")
    assert isinstance(pose, list) and isinstance(truth, list)
    assert math.hypot(pose[0] - truth[0], pose[1] - truth[1]) < 0.1
    assert 0 < pose[0] < world.width_m and 0 < pose[1] < world.height_m

    # The coverage on show is that of the downloaded map.
    floor = reachable_floor(world, RobotGeometry().radius_m)
    fc = np.floor((floor.centres_m[:, 0] - x_m) / res).astype(int)
    fr = cells.shape[0] - 1 - np.floor((floor.centres_m[:, 1] - y_m) / res).astype(int)
    inside = (fr >= 0) & (fr < cells.shape[0]) & (fc >= 0) & (fc < cells.shape[1])
    known = np.zeros(floor.cell_count, dtype=bool)
    known[inside] = cells[fr[inside], fc[inside]] != 205
    shown = page.request.get(f"/api/sessions/{session['id']}").json()["stats"]["coverage"]
    assert abs(shown - known.mean()) <= 0.01
    expect(page.locator("#stat-coverage")).to_have_text(f"{shown * 100:.0f} %")
    assert page_errors == []
