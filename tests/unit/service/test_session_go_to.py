"""Go-to in a session: the robot drives to a point of the map along a planned path."""

import asyncio
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.errors import ControlError, ServiceError
from backend.service.frames import decode_frame, encode_changes
from backend.service.live_view import Cursor
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only

# The arena is a 1.26 x 0.96 m box; the robot starts in its middle, at (0.63, 0.48), and a
# simulated session maps in the world frame.
GOAL = (0.35, 0.3)


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(
        storage, WorldCatalogue(storage), ServiceSettings(snapshot_interval_s=60.0)
    )


def arena(manager: SessionManager, **overrides: object) -> Session:
    settings: dict[str, Any] = {
        "world_id": "arena",
        "particles": 30,
        "max_steps": 200,
        "seed": 3,
        "policy": "teleop",
        **overrides,
    }
    return manager.create(SessionConfig(**settings))


def goal(session: Session) -> dict[str, Any]:
    report = session.stats()["goal"]
    assert isinstance(report, dict)
    return report


def true_distance_m(session: Session, point: tuple[float, float]) -> float:
    truth = session.source.link.ev3.true_pose  # type: ignore[attr-defined]
    return math.hypot(truth.x - point[0], truth.y - point[1])


async def until(condition: Any, timeout_s: float = 20.0) -> None:
    for _ in range(int(timeout_s / 0.01)):
        if condition():
            return
        await asyncio.sleep(0.01)
    raise AssertionError("never happened")


def test_a_created_teleop_session_given_a_goal_drives_there_and_then_waits(
    manager: SessionManager,
) -> None:
    session = arena(manager)

    async def scenario() -> int:
        await manager.control(session.id, "go_to", x=GOAL[0], y=GOAL[1])
        assert session.state == "running"  # a goal starts the session
        await until(lambda: goal(session)["status"] != "driving")
        steps = session.steps
        await asyncio.sleep(0.2)
        assert session.steps == steps  # arrived: the teleop session waits for commands again
        await session.stop()
        return steps

    steps = asyncio.run(scenario())
    report = goal(session)
    assert report["status"] == "arrived", report
    assert (report["x"], report["y"]) == GOAL and report["remaining_m"] is None
    assert true_distance_m(session, GOAL) < 0.1
    assert 3 <= steps <= 8  # 36 cm in moves of at most 20 cm, a scan after each
    assert session.view.changes_since(Cursor()).goal_path is None  # type: ignore[union-attr]


def test_a_goal_around_the_walls_of_a_maze_is_reached(manager: SessionManager) -> None:
    session = manager.create(
        SessionConfig(world_id="office", particles=30, max_steps=300, seed=3, policy="explore")
    )
    for _ in range(40):  # explore the office a little, then go back to the start
        session.step_blocking()
    start = session.source.world.start  # type: ignore[union-attr]
    target = (start.x, start.y)
    away_m = true_distance_m(session, target)

    async def set_goal() -> None:
        await manager.control(session.id, "go_to", x=target[0], y=target[1])
        await session.pause()

    asyncio.run(set_goal())
    for _ in range(60):
        if goal(session)["status"] != "driving":
            break
        session.step_blocking()
    assert goal(session)["status"] == "arrived", goal(session)
    assert away_m > 0.5 and true_distance_m(session, target) < 0.1


def test_the_path_is_in_the_frames_while_driving(manager: SessionManager) -> None:
    session = arena(manager)
    session.step_blocking()

    async def set_goal() -> None:
        await session.go_to(*GOAL)
        await session.pause()  # the goal stays while paused; nothing has stepped yet

    asyncio.run(set_goal())
    assert goal(session)["status"] == "driving"
    session.step_blocking()  # plans and makes the first move
    changes = session.view.changes_since(Cursor())
    assert changes is not None and changes.goal_path is not None
    frame = decode_frame(encode_changes(changes, session.id))
    path = frame.sections["goal_path"]
    assert path.dtype == np.float64 and path.shape[1] == 2 and len(path) >= 2
    np.testing.assert_allclose(path[-1], GOAL)
    assert frame.meta["stats"]["goal"]["status"] == "driving"
    assert frame.meta["stats"]["goal"]["remaining_m"] > 0.1


def test_teleop_cancels_the_goal_and_plays_the_command(manager: SessionManager) -> None:
    session = arena(manager, speed=1.0)  # a step takes about 5 s: time to take over

    async def scenario() -> None:
        await manager.control(session.id, "go_to", x=GOAL[0], y=GOAL[1])
        await until(lambda: session.steps >= 1)
        session.teleop("left")
        await until(lambda: session.steps >= 2)
        await session.stop()

    asyncio.run(scenario())
    report = goal(session)
    assert report["status"] == "cancelled" and "teleop" in report["detail"]
    assert true_distance_m(session, GOAL) > 0.1


def test_a_new_goal_replaces_the_old_and_cancel_goal_stops_driving(
    manager: SessionManager,
) -> None:
    session = arena(manager, speed=1.0)

    async def scenario() -> tuple[Any, Any]:
        await manager.control(session.id, "go_to", x=GOAL[0], y=GOAL[1])
        first = session._run.goal
        await until(lambda: session.steps >= 1)
        await manager.control(session.id, "go_to", x=0.9, y=0.6)
        second = session._run.goal
        await manager.control(session.id, "cancel_goal")
        await manager.control(session.id, "cancel_goal")  # nothing to cancel: no harm
        await session.stop()
        return first, second

    first, second = asyncio.run(scenario())
    assert first.status == "cancelled" and first.detail == "replaced by a new goal"
    assert second.status == "cancelled" and goal(session)["x"] == 0.9


def test_stop_cancels_a_goal_and_reset_forgets_it(manager: SessionManager) -> None:
    session = arena(manager, speed=1.0)

    async def scenario() -> None:
        await manager.control(session.id, "go_to", x=GOAL[0], y=GOAL[1])
        await until(lambda: session.steps >= 1)
        await session.stop()
        report = goal(session)
        assert report["status"] == "cancelled" and "stopped" in report["detail"]
        with pytest.raises(ControlError, match="finished") as refused:
            await manager.control(session.id, "go_to", x=GOAL[0], y=GOAL[1])
        assert refused.value.status == 409
        await session.reset()

    asyncio.run(scenario())
    assert session.stats()["goal"] is None


def test_an_exploring_session_goes_to_the_goal_then_explores_on(manager: SessionManager) -> None:
    session = arena(manager, policy="explore")
    for _ in range(3):
        session.step_blocking()

    async def scenario() -> None:
        await manager.control(session.id, "go_to", x=GOAL[0], y=GOAL[1])
        await until(lambda: goal(session)["status"] != "driving")
        arrived_at = session.steps
        await until(lambda: session.steps > arrived_at + 2 or session.state != "running")
        assert session.steps > arrived_at + 2 or session.stats()["finish_reason"] == "explored"
        await session.stop()

    asyncio.run(scenario())
    assert goal(session)["status"] == "arrived"


def test_a_goal_in_a_wall_or_in_unseen_space_is_refused(manager: SessionManager) -> None:
    session = arena(manager)
    for _ in range(3):  # a wall cell needs two hits: scans in place map the arena's walls
        session.step_blocking()

    async def refused(x: float, y: float) -> ServiceError:
        with pytest.raises(ServiceError) as error:
            await manager.control(session.id, "go_to", x=x, y=y)
        return error.value

    async def scenario() -> list[ServiceError]:
        return [await refused(0.005, 0.48), await refused(0.1, -0.2), await refused(1.0, 5.0)]

    wall, unseen, outside = asyncio.run(scenario())
    assert wall.status == 422 and "in a wall" in wall.detail
    assert unseen.status == 422 and "not seen yet" in unseen.detail
    assert outside.status == 422 and "outside the map" in outside.detail
    assert session.state == "created" and session.stats()["goal"] is None  # nothing started


def test_a_replay_cannot_be_driven(manager: SessionManager) -> None:
    live = arena(manager, policy="wall-follow", max_steps=3)
    for _ in range(3):
        live.step_blocking()
    replay = manager.create(SessionConfig(log_id=live.id, particles=10))

    async def scenario() -> None:
        with pytest.raises(ControlError, match="replay") as error:
            await manager.control(replay.id, "go_to", x=0.5, y=0.5)
        assert error.value.status == 409

    asyncio.run(scenario())


# ---------------------------------------------------------------- over REST and the socket


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    app = create_app(tmp_path / "data", frontend_dist=tmp_path / "none")
    with TestClient(app, base_url=LOOPBACK_URL) as c:
        yield c


def test_go_to_over_rest_with_bad_numbers_is_422(client: TestClient) -> None:
    body = {"world_id": "arena", "particles": 10, "policy": "teleop"}
    session_id = client.post("/api/sessions", json=body).json()["id"]
    url = f"/api/sessions/{session_id}/control"
    headers = {"Content-Type": "application/json"}
    for bad in (
        '{"action": "go_to", "x": 0.4}',
        '{"action": "go_to", "x": NaN, "y": 0.4}',
        '{"action": "go_to", "x": 0.4, "y": Infinity}',
        '{"action": "go_to", "x": "left", "y": 0.4}',
    ):
        reply = client.post(url, content=bad, headers=headers)
        assert reply.status_code == 422, (bad, reply.text)
    assert client.get(f"/api/sessions/{session_id}").json()["state"] == "created"

    reply = client.post(url, json={"action": "go_to", "x": GOAL[0], "y": GOAL[1]})
    assert reply.status_code == 200, reply.text
    info = reply.json()
    assert info["state"] == "running"
    assert info["stats"]["goal"]["status"] in ("driving", "arrived")
    assert client.post(url, json={"action": "cancel_goal"}).status_code == 200
    client.post(url, json={"action": "stop"})


def test_go_to_over_the_socket(client: TestClient) -> None:
    body = {"world_id": "arena", "particles": 10, "policy": "teleop", "max_steps": 100}
    session_id = client.post("/api/sessions", json=body).json()["id"]
    with client.websocket_connect(f"ws://127.0.0.1/ws/sessions/{session_id}") as ws:
        assert decode_frame(ws.receive_bytes()).type == "snapshot"
        ws.send_json({"type": "control", "action": "go_to", "x": "far", "y": 0.3})
        frame = decode_frame(ws.receive_bytes())
        assert frame.type == "error" and frame.meta["status"] == 422
        ws.send_json({"type": "control", "action": "go_to", "x": GOAL[0], "y": GOAL[1]})
        status = None
        for _ in range(500):
            frame = decode_frame(ws.receive_bytes())
            assert frame.type != "error", frame.meta
            status = (frame.meta["stats"].get("goal") or {}).get("status")
            if status == "arrived":
                break
        assert status == "arrived"
        assert "goal_path" not in frame.sections  # drawn only while driving
        ws.send_json({"type": "control", "action": "stop"})
