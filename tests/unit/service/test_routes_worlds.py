import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient
from PIL import Image

from backend.service.app import create_app
from backend.sim.world import MAX_IMAGE_BYTES

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only

BUNDLED = {
    "arena",
    "labyrinth",
    "loops",
    "office",
    "hexagon",
    "large_maze",
    "narrow_maze",
    "round_hall",
    "cave",
}


def png(pixels: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(pixels.astype(np.uint8), mode="L").save(buffer, format="PNG")
    return buffer.getvalue()


def room(width_px: int = 60, height_px: int = 40) -> np.ndarray:
    """A walled room, 1 px = 1 cm: white floor, 2 px black walls."""
    pixels = np.full((height_px, width_px), 255, dtype=np.uint8)
    pixels[:2, :] = pixels[-2:, :] = 0
    pixels[:, :2] = pixels[:, -2:] = 0
    return pixels


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(
        create_app(tmp_path / "data", frontend_dist=tmp_path / "none"), base_url=LOOPBACK_URL
    ) as c:
        yield c


def test_lists_the_bundled_worlds(client: TestClient) -> None:
    worlds = client.get("/api/worlds").json()
    assert {w["id"] for w in worlds} == BUNDLED
    arena = client.get("/api/worlds/arena").json()
    assert arena["source"] == "bundled"
    assert arena["resolution_m"] == 0.01
    assert (arena["width_px"], arena["height_px"]) == (126, 96)
    assert arena["start"] == [0.63, 0.48, 0.0]
    assert arena["image_url"] == "/api/worlds/arena/image"


def test_world_image_is_a_png_of_the_walls(client: TestClient) -> None:
    reply = client.get("/api/worlds/arena/image")
    assert reply.status_code == 200
    assert reply.headers["content-type"] == "image/png"
    image = Image.open(io.BytesIO(reply.content))
    assert image.size == (126, 96)


def test_unknown_world_is_404_with_a_detail(client: TestClient) -> None:
    for path in ("/api/worlds/nope", "/api/worlds/nope/image"):
        reply = client.get(path)
        assert reply.status_code == 404, path
        assert "GET /api/worlds" in reply.json()["detail"]
    assert client.get("/api/worlds/..%2F..%2Fetc/image").status_code == 404


def test_upload_an_image_with_default_placement(client: TestClient) -> None:
    reply = client.post(
        "/api/worlds", files={"image": ("../../evil name.png", png(room()), "image/png")}
    )
    assert reply.status_code == 201, reply.text
    world_id = reply.json()["id"]
    world = client.get(f"/api/worlds/{world_id}").json()
    assert world["source"] == "uploaded"
    assert world["name"] == "evil name"  # a display name only
    assert world["resolution_m"] == 0.01
    assert (world["width_px"], world["height_px"]) == (60, 40)
    x, y, _ = world["start"]
    assert 0.07 <= x <= 0.53 and 0.07 <= y <= 0.33
    assert {w["id"] for w in client.get("/api/worlds").json()} == BUNDLED | {world_id}
    image = Image.open(io.BytesIO(client.get(f"/api/worlds/{world_id}/image").content))
    assert image.size == (60, 40)


def test_uploaded_files_are_stored_under_server_ids(client: TestClient, tmp_path: Path) -> None:
    reply = client.post("/api/worlds", files={"image": ("../../x.png", png(room()), "image/png")})
    world_id = reply.json()["id"]
    stored = sorted(p.name for p in (tmp_path / "data" / "worlds").iterdir())
    assert stored == [f"{world_id}.png", f"{world_id}.yaml"]
    assert not (tmp_path / "x.png").exists()


def test_upload_with_form_fields(client: TestClient) -> None:
    reply = client.post(
        "/api/worlds",
        files={"image": ("room.png", png(room()), "image/png")},
        data={"resolution": "0.02", "start_x": "0.4", "start_y": "0.3", "start_theta": "1.5"},
    )
    assert reply.status_code == 201, reply.text
    world = client.get(f"/api/worlds/{reply.json()['id']}").json()
    assert world["resolution_m"] == 0.02
    assert world["start"] == pytest.approx([0.4, 0.3, 1.5])


def test_upload_with_a_yaml_whose_image_name_is_ignored(client: TestClient) -> None:
    doc = {
        "image": "/etc/passwd",
        "resolution": 0.02,
        "origin": [1.0, 2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "start": [1.6, 2.4, 0.0],
    }
    reply = client.post(
        "/api/worlds",
        files={
            "image": ("room.png", png(room()), "image/png"),
            "yaml": ("room.yaml", yaml.safe_dump(doc).encode(), "application/yaml"),
        },
    )
    assert reply.status_code == 201, reply.text
    world = client.get(f"/api/worlds/{reply.json()['id']}").json()
    assert world["origin"] == [1.0, 2.0]
    assert world["start"] == pytest.approx([1.6, 2.4, 0.0])


@pytest.mark.parametrize(
    ("files", "data", "status", "words"),
    [
        ({"image": ("a.png", b"", "image/png")}, {}, 415, "empty"),
        ({"image": ("a.txt", b"hello, not an image", "text/plain")}, {}, 415, "not an image"),
        ({"image": ("a.png", png(np.zeros((20, 20))), "image/png")}, {}, 422, "no free space"),
        ({"image": ("a.png", png(np.full((20, 20), 255)), "image/png")}, {}, 422, "no walls"),
        (
            {"image": ("a.png", png(np.full((4100, 10), 255)), "image/png")},
            {},
            413,
            "4096x4096",
        ),
        ({"image": ("a.png", png(room()), "image/png")}, {"start_x": "0.01"}, 422, "start_y"),
        (
            {"image": ("a.png", png(room()), "image/png")},
            {"start_x": "0.01", "start_y": "0.01"},
            422,
            "wall",
        ),
        (
            {"image": ("a.png", png(room()), "image/png")},
            {"start_x": "5", "start_y": "5"},
            422,
            "outside",
        ),
        ({"image": ("a.png", png(room()), "image/png")}, {"resolution": "-1"}, 422, "resolution"),
        ({"image": ("a.png", png(room()), "image/png")}, {"resolution": "abc"}, 422, "resolution"),
        (
            {
                "image": ("a.png", png(room()), "image/png"),
                "yaml": ("a.yaml", b"resolution: [unclosed", "application/yaml"),
            },
            {},
            422,
            "YAML",
        ),
        (
            {
                "image": ("a.png", png(room()), "image/png"),
                "yaml": ("a.yaml", b"resolution: 0.01\n", "application/yaml"),
            },
            {},
            422,
            "origin",
        ),
        ({}, {}, 422, "image"),
    ],
)
def test_bad_uploads_say_what_was_wrong(
    client: TestClient, files: dict, data: dict, status: int, words: str
) -> None:
    reply = client.post("/api/worlds", files=files, data=data)
    assert reply.status_code == status, reply.text
    detail = reply.json()["detail"]
    assert isinstance(detail, str)
    assert words.lower() in detail.lower()
    assert len(client.get("/api/worlds").json()) == len(BUNDLED)


def test_an_upload_over_10_mb_is_413(client: TestClient) -> None:
    big = png(room()) + b"\0" * MAX_IMAGE_BYTES
    reply = client.post("/api/worlds", files={"image": ("big.png", big, "image/png")})
    assert reply.status_code == 413
    assert "MB" in reply.json()["detail"]


def test_uploaded_worlds_are_listed_after_a_restart(tmp_path: Path) -> None:
    with TestClient(create_app(tmp_path / "data"), base_url=LOOPBACK_URL) as c:
        world_id = c.post(
            "/api/worlds", files={"image": ("r.png", png(room()), "image/png")}
        ).json()["id"]
    with TestClient(create_app(tmp_path / "data"), base_url=LOOPBACK_URL) as c:
        assert c.get(f"/api/worlds/{world_id}").status_code == 200
        assert c.get(f"/api/worlds/{world_id}/image").status_code == 200


def test_a_declared_oversized_upload_is_refused_before_reading(client: TestClient) -> None:
    reply = client.post(
        "/api/worlds",
        content=b"x" * 100,
        headers={
            "content-type": "multipart/form-data; boundary=x",
            "content-length": str(50 << 20),
        },
    )
    assert reply.status_code == 413 and "limit" in reply.json()["detail"]


# --- map_server YAML and fields: negate, thresholds, mode ----------------------------------------


def files_with_yaml(pixels: np.ndarray, yaml_text: str) -> dict:
    return {
        "image": ("maze.png", png(pixels), "image/png"),
        "yaml": ("maze.yaml", yaml_text.encode(), "application/yaml"),
    }


def uploaded(client: TestClient, reply: Any) -> dict:
    assert reply.status_code == 201, reply.text
    return client.get(f"/api/worlds/{reply.json()['id']}").json()


def test_bundled_worlds_show_map_servers_defaults(client: TestClient) -> None:
    for world in client.get("/api/worlds").json():
        assert (world["negate"], world["occupied_thresh"], world["free_thresh"]) == (
            False,
            0.65,
            0.196,
        )
        assert world["mode"] == "trinary"


def test_a_yaml_gives_resolution_origin_negate_thresholds_and_mode(client: TestClient) -> None:
    text = (
        "image: elsewhere/map.pgm\nresolution: 0.02\norigin: [-1.0, 0.5, 0.0]\nnegate: 1\n"
        "occupied_thresh: 0.7\nfree_thresh: 0.3\nmode: scale\n"
    )
    world = uploaded(client, client.post("/api/worlds", files=files_with_yaml(255 - room(), text)))
    assert world["resolution_m"] == 0.02
    assert world["origin"] == [-1.0, 0.5]
    assert (world["negate"], world["occupied_thresh"], world["free_thresh"]) == (True, 0.7, 0.3)
    assert world["mode"] == "scale"
    walls = np.asarray(Image.open(io.BytesIO(client.get(world["image_url"]).content)))
    assert np.array_equal(walls == 0, room() == 0)  # stored black on white, whatever negate


def test_form_fields_override_the_yaml(client: TestClient) -> None:
    text = "resolution: 0.05\norigin: [3.0, 4.0, 0.0]\nnegate: 1\nstart: [4.5, 5.0, 0.0]\n"
    data = {
        "resolution": "0.01",
        "origin_x": "0",
        "origin_y": "0",
        "negate": "0",
        "free_thresh": "0.25",
        "start_x": "0.3",
        "start_y": "0.2",
    }
    reply = client.post("/api/worlds", files=files_with_yaml(room(), text), data=data)
    world = uploaded(client, reply)
    assert world["resolution_m"] == 0.01 and world["origin"] == [0.0, 0.0]
    assert (world["negate"], world["free_thresh"]) == (False, 0.25)
    assert world["start"] == pytest.approx([0.3, 0.2, 0.0])


def test_a_yaml_without_resolution_or_origin_takes_them_from_the_fields(
    client: TestClient,
) -> None:
    data = {"resolution": "0.02", "origin_x": "1", "origin_y": "2"}
    reply = client.post("/api/worlds", files=files_with_yaml(room(), "negate: 0\n"), data=data)
    world = uploaded(client, reply)
    assert world["resolution_m"] == 0.02 and world["origin"] == [1.0, 2.0]


def test_negate_field_reads_an_inverted_maze(client: TestClient) -> None:
    files = {"image": ("inverted.png", png(255 - room()), "image/png")}
    refused = client.post("/api/worlds", files=files)
    assert refused.status_code == 422
    detail = refused.json()["detail"]
    assert "no free space wide enough" in detail
    assert "it looks inverted: white walls on black? upload with negate" in detail
    assert len(client.get("/api/worlds").json()) == len(BUNDLED)
    world = uploaded(client, client.post("/api/worlds", files=files, data={"negate": "true"}))
    assert world["negate"] is True
    walls = np.asarray(Image.open(io.BytesIO(client.get(world["image_url"]).content)))
    assert np.array_equal(walls == 0, room() == 0)


def test_grey_between_the_thresholds_is_wall_and_free_thresh_makes_it_floor(
    client: TestClient,
) -> None:
    pixels = room()
    pixels[10:30, 30:50] = 150  # occupancy 0.41: unknown by map_server's defaults
    world = uploaded(client, client.post("/api/worlds", files={"image": ("g.png", png(pixels))}))
    walls = np.asarray(Image.open(io.BytesIO(client.get(world["image_url"]).content))) == 0
    assert walls[10:30, 30:50].all()
    reply = client.post(
        "/api/worlds", files={"image": ("g.png", png(pixels))}, data={"free_thresh": "0.5"}
    )
    lenient = uploaded(client, reply)
    walls = np.asarray(Image.open(io.BytesIO(client.get(lenient["image_url"]).content))) == 0
    assert not walls[10:30, 30:50].any()
    assert lenient["free_thresh"] == 0.5


def test_stored_worlds_keep_their_rule_after_a_restart(tmp_path: Path) -> None:
    files = {"image": ("inverted.png", png(255 - room()), "image/png")}
    data = {"negate": "1", "occupied_thresh": "0.8", "free_thresh": "0.1"}
    with TestClient(create_app(tmp_path / "data"), base_url=LOOPBACK_URL) as c:
        world_id = c.post("/api/worlds", files=files, data=data).json()["id"]
    with TestClient(create_app(tmp_path / "data"), base_url=LOOPBACK_URL) as c:
        world = c.get(f"/api/worlds/{world_id}").json()
    assert (world["negate"], world["occupied_thresh"], world["free_thresh"]) == (True, 0.8, 0.1)


@pytest.mark.parametrize(
    ("yaml_text", "data", "words"),
    [
        (None, {"occupied_thresh": "1.5"}, "occupied_thresh must be a probability between 0 and 1"),
        (None, {"free_thresh": "-0.1"}, "free_thresh must be a probability between 0 and 1"),
        (None, {"free_thresh": "nan"}, "free_thresh must be a probability"),
        (None, {"free_thresh": "0.7"}, "free_thresh 0.7 is not below occupied_thresh 0.65"),
        (None, {"free_thresh": "0.5", "occupied_thresh": "0.5"}, "free_thresh 0.5 is not below"),
        (None, {"free_thresh": "lots"}, "free_thresh"),
        (None, {"negate": "maybe"}, "negate"),
        ("resolution: 0.01\norigin: [0, 0, 0]\nfree_thresh: 0.9\n", {}, "YAML field free_thresh"),
        ("resolution: 0.01\norigin: [0, 0, 0]\n", {"occupied_thresh": "0.1"}, "free_thresh"),
        ("resolution: 0.01\norigin: [0, 0, 0]\nnegate: 2\n", {}, "YAML field negate"),
        ("resolution: 0.01\norigin: [0, 0, 0]\nmode: raw\n", {}, "YAML field mode"),
        ("resolution: fine\norigin: [0, 0, 0]\n", {}, "YAML field resolution"),
        ("origin: [0, 0, 0]\n", {}, "resolution is missing"),
        ("resolution: 0.01\norigin: [0, 0]\n", {}, "YAML field origin"),
        ("resolution: 0.01\norigin: [0, 0, 0]\n\tbad: [\n", {}, "not valid YAML"),
        ("just a line of text\n", {}, "must be a mapping"),
    ],
)
def test_bad_rules_are_422_naming_the_field_and_nothing_is_stored(
    client: TestClient, yaml_text: str | None, data: dict, words: str
) -> None:
    files = {"image": ("room.png", png(room()), "image/png")}
    if yaml_text is not None:
        files = files_with_yaml(room(), yaml_text)
    reply = client.post("/api/worlds", files=files, data=data)
    assert reply.status_code == 422, reply.text
    assert words in reply.json()["detail"]
    assert len(client.get("/api/worlds").json()) == len(BUNDLED)
    assert list((client.app.state.data_dir / "worlds").iterdir()) == []  # type: ignore[attr-defined]


def test_a_yaml_sent_as_the_image_is_told_where_it_belongs(client: TestClient) -> None:
    text = b"image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
    reply = client.post("/api/worlds", files={"image": ("map.yaml", text, "application/yaml")})
    assert reply.status_code == 415
    detail = reply.json()["detail"]
    assert "map_server YAML, not an image" in detail and "yaml file" in detail
