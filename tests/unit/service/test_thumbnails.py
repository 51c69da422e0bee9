"""Thumbnails of session maps: the pictures (``backend.service.thumbnails``) and the route
``GET /api/sessions/{id}/thumbnail.png`` over them."""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from backend.service import session_manager
from backend.service.access import AccessPolicy, new_token
from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.thumbnails import (
    FREE,
    OCCUPIED,
    THUMBNAIL_SIDE_PX,
    UNKNOWN,
    Thumbnails,
    classes_of_tiles,
    reduce_classes,
    thumbnail_png,
)

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only
SETTINGS = ServiceSettings(max_particles=50, max_steps=500)
BLACK, GREY, WHITE = 0, 205, 255


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    app = create_app(tmp_path / "data", frontend_dist=tmp_path / "none", settings=SETTINGS)
    with TestClient(app, base_url=LOOPBACK_URL) as c:
        yield c


def create(client: TestClient, **body: object) -> str:
    reply = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 10, "max_steps": 5, **body}
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def step(client: TestClient, session_id: str, times: int = 1) -> None:
    for _ in range(times):
        reply = client.post(f"/api/sessions/{session_id}/control", json={"action": "step"})
        assert reply.status_code == 200, reply.text


def finish(client: TestClient, session_id: str) -> None:
    client.post(f"/api/sessions/{session_id}/control", json={"action": "start"})
    for _ in range(1000):
        if client.get(f"/api/sessions/{session_id}").json()["state"] == "finished":
            return
        time.sleep(0.01)
    raise AssertionError("the session did not finish")


def picture(client: TestClient, session_id: str) -> np.ndarray:
    """The thumbnail's grey levels, rows-down (decoded as any PNG reader would)."""
    reply = client.get(f"/api/sessions/{session_id}/thumbnail.png")
    assert reply.status_code == 200, reply.text
    assert reply.headers["content-type"] == "image/png"
    image = Image.open(io.BytesIO(reply.content))
    assert image.format == "PNG" and image.mode == "L"
    pixels = np.asarray(image)
    assert max(pixels.shape) <= THUMBNAIL_SIDE_PX
    return pixels


# --- the pictures ----------------------------------------------------------------------------


def test_reducing_a_map_keeps_its_thin_walls() -> None:
    classes = np.full((300, 400), FREE, dtype=np.int8)
    classes[:, 200] = OCCUPIED  # a wall one cell thick
    classes[:10, :] = UNKNOWN
    reduced = reduce_classes(classes)
    assert reduced.shape == (100, 134)  # 3 by 3 cells a pixel: 400 / 3 fits in 160
    assert (reduced[3:, 66] == OCCUPIED).all()  # the wall, in every row it is in
    assert (reduced[:3] == UNKNOWN).all() and reduced[3, 0] == FREE  # row 3: cells 9 to 11
    assert reduce_classes(classes[:100, :150]).shape == (100, 150)  # small maps stay as they are


def test_live_tiles_are_laid_out_with_the_map_y_up() -> None:
    size = 4
    free_tile = np.zeros((size, size), dtype=np.uint8)  # p(occupied) 0
    wall_tile = np.full((size, size), 254, dtype=np.uint8)  # p(occupied) 1
    classes = classes_of_tiles({(0, 0): free_tile, (1, 1): wall_tile}, size)
    assert classes.shape == (2 * size, 2 * size)
    assert (classes[:size, size:] == OCCUPIED).all()  # tile (1, 1): top right
    assert (classes[size:, :size] == FREE).all()  # tile (0, 0): bottom left
    assert (classes[:size, :size] == UNKNOWN).all()  # no tile there
    pixels = np.asarray(Image.open(io.BytesIO(thumbnail_png(classes))))
    assert pixels.shape == (2 * size, 2 * size)
    assert {int(v) for v in np.unique(pixels)} == {BLACK, GREY, WHITE}


def test_a_thumbnail_is_made_again_only_when_its_key_changes() -> None:
    made: list[int] = []

    def render() -> bytes:
        made.append(1)
        return thumbnail_png(np.zeros((3, 3), dtype=np.int8))

    thumbnails = Thumbnails(capacity=2)
    first = thumbnails.get("a", (1, None), render)
    assert thumbnails.get("a", (1, None), render) is first and len(made) == 1
    assert thumbnails.get("a", (2, None), render).etag == first.etag  # same bytes, same tag
    assert len(made) == 2
    thumbnails.get("b", 0, render)
    thumbnails.get("c", 0, render)  # beyond the capacity: "a", the least recent, is dropped
    thumbnails.get("a", (2, None), render)
    assert len(made) == 5


# --- the route -------------------------------------------------------------------------------


def test_a_simulated_session_shows_its_world_before_its_first_scan_then_its_map(
    client: TestClient,
) -> None:
    session_id = create(client, world_id="labyrinth", max_steps=50)  # 243 x 195 px
    world = picture(client, session_id)
    assert world.shape == (98, 122)  # scaled down by 2 to fit in 160 px
    assert {int(v) for v in np.unique(world)} == {BLACK, WHITE}  # walls and floor, no unknown
    step(client, session_id, 3)
    mapped = picture(client, session_id)
    assert {int(v) for v in np.unique(mapped)} == {BLACK, GREY, WHITE}
    assert (mapped == BLACK).sum() > 10  # the walls the scans hit
    assert not np.array_equal(mapped, world)


def test_a_fresh_replay_has_no_thumbnail_until_its_first_step(client: TestClient) -> None:
    recorded = create(client, max_steps=4)
    finish(client, recorded)
    log = client.get(f"/api/sessions/{recorded}/log.jsonl").content
    log_id = client.post("/api/logs", files={"log": ("run.jsonl", log)}).json()["id"]
    replay = create(client, world_id=None, log_id=log_id)
    reply = client.get(f"/api/sessions/{replay}/thumbnail.png")
    assert reply.status_code == 404
    assert reply.json()["detail"] == (
        "this replay has no map yet, so no thumbnail: it is drawn after the first scan "
        "(start or step the session)"
    )
    # One 36-beam scan's hits lie 8 cm and more apart: the live map's hygiene takes each for a
    # stray dot (docs/slam_tuning.md, "Live map hygiene"); the second scan confirms the walls.
    step(client, replay, 2)
    assert (picture(client, replay) == BLACK).any()
    assert client.get("/api/sessions/" + "0" * 32 + "/thumbnail.png").status_code == 404


def test_a_panel_that_polls_gets_the_picture_made_once_per_change(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    made: list[tuple[int, ...]] = []

    def counted(classes: np.ndarray) -> bytes:
        made.append(classes.shape)
        return thumbnail_png(classes)

    monkeypatch.setattr(session_manager, "thumbnail_png", counted)
    session_id = create(client, max_steps=50)
    step(client, session_id)
    for _ in range(1000):  # the step's map files in place: the session stands still
        if not client.get(f"/api/sessions/{session_id}").json()["saving_map"]:
            break
        time.sleep(0.01)
    url = f"/api/sessions/{session_id}/thumbnail.png"
    first = client.get(url)
    for _ in range(3):
        client.get(f"/api/sessions/{session_id}")  # the panel's poll
        again = client.get(url)
        assert again.content == first.content
    assert len(made) == 1
    etag = again.headers["etag"]
    assert client.get(url, headers={"If-None-Match": etag}).status_code == 304
    made.clear()
    step(client, session_id)
    changed = client.get(url, headers={"If-None-Match": etag})
    assert changed.status_code == 200 and changed.headers["etag"] != etag and len(made) == 1


def test_a_stored_session_shows_its_last_snapshot(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with TestClient(create_app(data, settings=SETTINGS), base_url=LOOPBACK_URL) as c:
        done = create(c, max_steps=20)
        finish(c, done)
    with TestClient(create_app(data, settings=SETTINGS), base_url=LOOPBACK_URL) as c:
        assert c.get(f"/api/sessions/{done}").json()["live"] is False
        pixels = picture(c, done)  # from the snapshot's map.npy
        assert (pixels == BLACK).any() and (pixels == WHITE).any()


def test_the_thumbnail_needs_the_token(tmp_path: Path) -> None:
    token = new_token()
    app = create_app(tmp_path / "data", settings=SETTINGS, access=AccessPolicy(token=token))
    with TestClient(app, base_url=LOOPBACK_URL) as c:
        headers = {"Authorization": f"Bearer {token}"}
        body = {"world_id": "arena", "particles": 10, "max_steps": 5}
        reply = c.post("/api/sessions", json=body, headers=headers)
        url = f"/api/sessions/{reply.json()['id']}/thumbnail.png"
        assert c.get(url).status_code == 401
        assert c.get(url, headers=headers).status_code == 200
