"""Input that used to cost a 500 (or the WebSocket handler) gets a 4xx in words, and the
server goes on serving: absurd resolutions, a speed without a value or at infinity, huge
seeds, deeply nested or oversized WebSocket messages."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession

from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.frames import MAX_CLIENT_MESSAGE_CHARS, Frame, decode_frame
from backend.sim.world import WorldError, load_world, world_from_image
from tests.support.maps import room_png

SERVER = "http://127.0.0.1"


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    app = create_app(tmp_path / "data", tmp_path / "none")
    with TestClient(app, base_url=SERVER, raise_server_exceptions=False) as c:
        yield c


def session(client: TestClient) -> str:
    reply = client.post("/api/sessions", json={"world_id": "arena", "particles": 10})
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def receive(ws: WebSocketTestSession) -> Frame:
    return decode_frame(ws.receive_bytes())


@pytest.mark.parametrize("resolution", ["1e308", "1e300", "0.00001", "5", "nan", "-1"])
def test_an_absurd_resolution_is_refused_naming_the_range(
    client: TestClient, resolution: str
) -> None:
    files = {"image": ("room.png", room_png(), "image/png")}
    reply = client.post("/api/worlds", files=files, data={"resolution": resolution})
    assert reply.status_code == 422
    assert "between 0.001 and 1 metres per pixel" in reply.json()["detail"]
    ok = client.post("/api/worlds", files=files, data={"resolution": "0.02"})
    assert ok.status_code == 201


def test_a_far_origin_is_refused(tmp_path: Path) -> None:
    """The YAML of a world (bundled, or saved by the catalogue) passes the same check."""
    (tmp_path / "room.png").write_bytes(room_png())
    (tmp_path / "room.yaml").write_text(
        "image: room.png\nresolution: 0.01\norigin: [1.0e+300, 0.0, 0.0]\n"
    )
    with pytest.raises(WorldError, match="origin x must be a number of metres within"):
        load_world(tmp_path / "room.yaml")
    with pytest.raises(WorldError, match="origin y"):
        world_from_image(room_png(), origin=(0.0, float("inf")))


def test_speed_without_a_value_or_at_infinity_is_refused(client: TestClient) -> None:
    session_id = session(client)
    control = f"/api/sessions/{session_id}/control"
    reply = client.post(control, json={"action": "speed"})
    assert reply.status_code == 422 and "needs a number" in reply.json()["detail"]
    infinite = client.post(
        control,
        content=b'{"action": "speed", "speed": Infinity}',
        headers={"content-type": "application/json"},
    )
    assert infinite.status_code == 422
    created = client.post(
        "/api/sessions",
        content=b'{"world_id": "arena", "particles": 10, "speed": Infinity}',
        headers={"content-type": "application/json"},
    )
    assert created.status_code == 422 and "speed" in created.json()["detail"]
    assert (
        client.post(control, json={"action": "speed", "speed": 2.0}).json()["settings"]["speed"]
        == 2.0
    )


def test_a_huge_seed_is_refused(client: TestClient) -> None:
    reply = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 10, "seed": 10**30}
    )
    assert reply.status_code == 422 and "seed" in reply.json()["detail"]


def test_bad_websocket_messages_get_error_frames_and_the_stream_goes_on(client: TestClient) -> None:
    session_id = session(client)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        assert receive(ws).type == "snapshot"
        bad = {
            '{"type": "control", "action": "speed"}': "needs a number",
            "[" * 50_000 + "]" * 50_000: "characters",
            "[" * 2_000 + "]" * 2_000: "nests too deeply",
            "x" * (MAX_CLIENT_MESSAGE_CHARS + 1): "characters",
        }
        for message, said in bad.items():
            ws.send_text(message)
            frame = receive(ws)
            assert frame.type == "error" and said in frame.meta["detail"], message[:40]
        ws.send_json({"type": "control", "action": "step"})
        assert receive(ws).type == "update"


def test_concurrent_autostarts_at_the_limit_leave_no_refused_session_behind(tmp_path: Path) -> None:
    """Ten requests race for the last free place: one runs, nine are refused and gone."""
    settings = ServiceSettings(max_running_sessions=1)
    app = create_app(tmp_path / "data", tmp_path / "none", settings)
    body = {"world_id": "arena", "particles": 10, "max_steps": 100_000, "autostart": True}
    with TestClient(app, base_url=SERVER) as c:

        def create() -> int:
            return c.post("/api/sessions", json=body).status_code

        with ThreadPoolExecutor(10) as pool:
            statuses = sorted(pool.map(lambda _: create(), range(10)))
        assert statuses == [201] + [429] * 9
        listed = c.get("/api/sessions").json()
        assert [s["state"] for s in listed] == ["running"]
        folders = [p.name for p in (tmp_path / "data" / "sessions").iterdir()]
        assert folders == [listed[0]["id"]]  # the refused ones left no files either


def test_a_chunked_upload_is_counted_as_it_arrives_and_stopped_at_the_limit(
    tmp_path: Path,
) -> None:
    """No Content-Length: the body is counted while it streams in; 413 at the limit, and
    neither the world nor any file is kept."""
    settings = ServiceSettings(max_log_bytes=1024 * 1024)
    app = create_app(tmp_path / "data", tmp_path / "none", settings)
    boundary = "bound"
    head = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="log"; filename="big.jsonl"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n"
    ).encode()
    sent = 0

    def chunks() -> Iterator[bytes]:
        nonlocal sent
        yield head
        for _ in range(64):  # 64 MB, far over the 1 MB limit
            sent += 1
            yield b"x" * (1024 * 1024)
        yield f"\r\n--{boundary}--\r\n".encode()

    with TestClient(app, base_url=SERVER) as c:
        reply = c.post(
            "/api/logs",
            content=chunks(),
            headers={"content-type": f"multipart/form-data; boundary={boundary}"},
        )
        assert reply.status_code == 413 and "limit is 1 MB" in reply.json()["detail"]
        assert c.get("/api/health").status_code == 200
    logs_folder = tmp_path / "data" / "logs"
    assert not logs_folder.exists() or list(logs_folder.iterdir()) == []


def test_a_declared_length_over_the_limit_is_refused_before_the_body(client: TestClient) -> None:
    reply = client.post(
        "/api/sessions",
        content=b"{}",
        headers={"content-type": "application/json", "content-length": str(10**9)},
    )
    assert reply.status_code == 413 and "small JSON" in reply.json()["detail"]
