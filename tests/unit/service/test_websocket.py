import asyncio
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession
from starlette.websockets import WebSocketDisconnect

from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.frames import Frame, decode_frame
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.websocket import _send_frames
from backend.service.worlds import WorldCatalogue

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = ServiceSettings(max_frames_per_s=200)
    with TestClient(
        create_app(tmp_path / "data", tmp_path / "none", settings), base_url=LOOPBACK_URL
    ) as c:
        yield c


def create(client: TestClient, **body: object) -> str:
    reply = client.post(
        "/api/sessions", json={"world_id": "arena", "particles": 10, "max_steps": 15, **body}
    )
    assert reply.status_code == 201, reply.text
    return str(reply.json()["id"])


def receive(ws: WebSocketTestSession) -> Frame:
    return decode_frame(ws.receive_bytes())


class Rebuilt:
    """What a dashboard keeps: tiles by coordinates and the trajectory, from frames."""

    def __init__(self) -> None:
        self.tiles: dict[tuple[int, int], np.ndarray] = {}
        self.trajectory = np.zeros((0, 4))
        self.frames: list[Frame] = []

    def take(self, frame: Frame) -> None:
        self.frames.append(frame)
        if frame.type == "error":
            return
        if frame.type == "snapshot":
            self.tiles, self.trajectory = {}, np.zeros((0, 4))
        assert frame.meta["trajectory_from"] <= len(self.trajectory)  # rows may be rewritten
        self.trajectory = np.concatenate(
            [self.trajectory[: frame.meta["trajectory_from"]], frame.sections["trajectory"]]
        )
        for (tx, ty), cells in zip(
            frame.sections["tile_xy"], frame.sections["tile_cells"], strict=True
        ):
            self.tiles[(int(tx), int(ty))] = cells

    def until_state(self, ws: WebSocketTestSession, state: str) -> Frame:
        for _ in range(10_000):
            frame = receive(ws)
            self.take(frame)
            if frame.type != "error" and frame.meta["state"] == state:
                return frame
        raise AssertionError(f"never saw state {state}")


def engine_tiles(client: TestClient, session_id: str) -> dict[tuple[int, int], np.ndarray]:
    session = client.app.state.sessions.get(session_id)  # type: ignore[attr-defined]
    return {(t.tx, t.ty): t.cells for t in session.engine.full_map_tiles()}


def test_snapshot_then_updates_rebuild_the_engine_map(client: TestClient) -> None:
    session_id = create(client)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        first = receive(ws)
        assert first.type == "snapshot" and first.meta["state"] == "created"
        assert first.meta["protocol"] == 1 and first.meta["session"] == session_id
        world = first.meta["world"]
        assert world["image_url"] == "/api/worlds/arena/image"
        assert world["map_to_world"] == [0.0, 0.0, 0.0]  # the map is in the world frame
        view = Rebuilt()
        view.take(first)
        ws.send_json({"type": "control", "action": "start"})
        last = view.until_state(ws, "finished")
    assert {f.type for f in view.frames[1:]} == {"update"}
    assert last.meta["step"] == 14 and last.meta["stats"]["steps"] == 15
    assert last.sections["particles"].shape == (10, 4)
    assert abs(float(last.sections["particles"][:, 3].sum()) - 1.0) < 1e-4
    assert last.meta["truth"] is not None and last.meta["stats"]["position_error_m"] >= 0
    expected = engine_tiles(client, session_id)
    assert expected and expected.keys() <= view.tiles.keys()
    for key, cells in view.tiles.items():
        np.testing.assert_array_equal(cells, expected.get(key, np.full_like(cells, 255)))
    assert len(view.trajectory) == 15
    # At the end the viewer's map is the exported one: the map.png the session wrote.
    session = client.app.state.sessions.get(session_id)  # type: ignore[attr-defined]
    np.testing.assert_allclose(
        session.engine.best_map(rebuild=False).log_odds,
        session.engine.best_map(rebuild=True).log_odds,
        atol=1e-5,
    )


def test_a_malformed_message_gets_an_error_frame_and_the_socket_stays_open(
    client: TestClient,
) -> None:
    session_id = create(client, max_steps=3)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        assert receive(ws).type == "snapshot"
        for bad in ("{nope", '{"type": "control", "action": "fly"}', '"hello"'):
            ws.send_text(bad)
            frame = receive(ws)
            assert frame.type == "error", bad
            assert frame.meta["detail"]
        ws.send_bytes(b"\x00\x01")
        assert receive(ws).type == "error"
        ws.send_json({"type": "teleop", "command": "forward"})  # not a teleop session
        error = receive(ws)
        assert error.type == "error" and error.meta["status"] == 409
        ws.send_json({"type": "control", "action": "step"})
        frame = receive(ws)
        assert frame.type == "update" and frame.meta["step"] == 0


def test_two_viewers_see_the_same_run(client: TestClient) -> None:
    session_id = create(client, max_steps=10)
    path = f"ws://127.0.0.1/ws/sessions/{session_id}"
    with client.websocket_connect(path) as first, client.websocket_connect(path) as second:
        one, two = Rebuilt(), Rebuilt()
        one.take(receive(first))
        two.take(receive(second))
        first.send_json({"type": "control", "action": "start"})
        one.until_state(first, "finished")
        two.until_state(second, "finished")
    assert one.tiles.keys() == two.tiles.keys()
    for key in one.tiles:
        np.testing.assert_array_equal(one.tiles[key], two.tiles[key])
    np.testing.assert_array_equal(one.trajectory, two.trajectory)


def test_a_late_viewer_gets_everything_in_its_snapshot(client: TestClient) -> None:
    session_id = create(client, max_steps=6)
    client.post(f"/api/sessions/{session_id}/control", json={"action": "start"})
    for _ in range(1000):
        if client.get(f"/api/sessions/{session_id}").json()["state"] == "finished":
            break
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        snapshot = receive(ws)
    assert snapshot.type == "snapshot" and snapshot.meta["state"] == "finished"
    assert len(snapshot.sections["trajectory"]) == 6
    assert len(snapshot.sections["tile_xy"]) >= len(engine_tiles(client, session_id))
    # The true path comes whole too, row for row with the estimate, starting at the start
    # pose: the map is in the world frame.
    truth = snapshot.sections["truth_trajectory"]
    assert truth.shape == (6, 2) and np.isfinite(truth).all()
    start = client.get("/api/worlds/arena").json()["start"]
    np.testing.assert_allclose(truth[0], start[:2], atol=1e-6)
    np.testing.assert_allclose(truth[-1], snapshot.meta["truth"][:2])


def test_teleop_over_the_socket_moves_the_robot(client: TestClient) -> None:
    session_id = create(client, policy="teleop", max_steps=50)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        view = Rebuilt()
        view.take(receive(ws))
        ws.send_json({"type": "control", "action": "start"})
        ws.send_json({"type": "teleop", "command": "forward"})
        ws.send_json({"type": "teleop", "command": "forward"})
        for _ in range(1000):
            frame = receive(ws)
            view.take(frame)
            truth = frame.meta.get("truth")
            if truth is not None and truth[0] > 0.09:
                break
        else:
            raise AssertionError("the robot never moved")
        ws.send_json({"type": "control", "action": "stop"})
        view.until_state(ws, "finished")


def test_an_unknown_session_gets_an_error_and_is_closed(client: TestClient) -> None:
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{'0' * 32}") as ws:
        frame = receive(ws)
        assert frame.type == "error" and "no session" in frame.meta["detail"]
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_bytes()
    assert closed.value.code == 4404


def test_deleting_a_session_closes_its_viewers(client: TestClient) -> None:
    session_id = create(client)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        assert receive(ws).type == "snapshot"
        assert client.delete(f"/api/sessions/{session_id}").status_code == 204
        frame = receive(ws)
        assert frame.type == "error" and "deleted" in frame.meta["detail"]
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_bytes()
    assert closed.value.code == 4410


class StuckSocket:
    """A viewer whose network is blocked until ``gate`` opens; it records what was sent."""

    def __init__(self) -> None:
        self.gate = asyncio.Event()
        self.sent: list[bytes] = []

    async def send_bytes(self, data: bytes) -> None:
        await self.gate.wait()
        self.sent.append(data)

    async def close(self, code: int = 1000) -> None:
        pass


def test_a_slow_viewer_gets_one_coalesced_frame_not_a_queue(tmp_path: Path) -> None:
    storage = Storage(tmp_path / "data")
    settings = ServiceSettings(max_frames_per_s=1000)
    manager = SessionManager(storage, WorldCatalogue(storage), settings)
    # wall-follow: a run that goes on (exploring finishes the arena in some 25 scans)
    config = SessionConfig(world_id="arena", particles=10, max_steps=100_000, policy="wall-follow")
    session = manager.create(config)

    async def scenario() -> StuckSocket:
        socket = StuckSocket()
        changed = session.subscribe()
        sender = asyncio.create_task(
            _send_frames(socket, session, changed, asyncio.Lock(), manager)  # type: ignore[arg-type]
        )
        await session.start()
        while session.steps < 30:  # the viewer is stuck on its first frame meanwhile
            await asyncio.sleep(0.01)
        await session.pause()
        socket.gate.set()
        for _ in range(100):
            await asyncio.sleep(0.01)
        sender.cancel()
        return socket

    socket = asyncio.run(scenario())
    frames = [decode_frame(data) for data in socket.sent]
    assert frames[0].type == "snapshot"
    assert len(frames) <= 4  # the snapshot, then everything since in one or two updates
    last = frames[-1]
    assert last.meta["trajectory_length"] == session.steps >= 30
    assert last.meta["state"] == "paused"
    path = np.zeros((0, 4))
    for frame in frames:
        path = np.concatenate([path[: frame.meta["trajectory_from"]], frame.sections["trajectory"]])
    # nothing lost: the viewer holds the best particle's whole path, as the exports have it
    np.testing.assert_allclose(path, session.engine.best_trajectory())


def test_a_replay_of_a_simulator_run_shows_its_world_under_the_map(client: TestClient) -> None:
    recorded = create(client, world_id="labyrinth", max_steps=5)
    client.post(f"/api/sessions/{recorded}/control", json={"action": "start"})
    for _ in range(1000):
        if client.get(f"/api/sessions/{recorded}").json()["state"] == "finished":
            break
    replay = create(client, world_id=None, log_id=recorded, max_steps=100)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{replay}") as ws:
        snapshot = receive(ws)
    world = snapshot.meta["world"]
    assert world is not None and world["id"] == "labyrinth"
    assert world["image_url"] == "/api/worlds/labyrinth/image"
    assert client.get(world["image_url"]).status_code == 200


def test_the_frames_say_why_the_session_finished(client: TestClient) -> None:
    session_id = create(client, max_steps=4)
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        view = Rebuilt()
        first = receive(ws)
        assert first.meta["stats"].get("finish_reason") is None
        view.take(first)
        ws.send_json({"type": "control", "action": "start"})
        last = view.until_state(ws, "finished")
    assert last.meta["stats"]["finish_reason"] == "step limit"
