"""A session whose robot link dropped while it ran goes disconnected, and runs on by itself
when the link is back (``auto_resume``, on by default); the error that said the link was
lost goes when the state changes. Stopping lets the robot go for good."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from backend.links.base import LinkError
from backend.service.config import ServiceSettings
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.session_state import SessionState
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue
from tests.support.robot_links import RobotLike

LOST = (
    "the link to the EV3 was lost (the agent closed the connection); the session runs on by "
    "itself once it is back"
)
LOST_NO_RESUME = (
    "the link to the EV3 was lost (the agent closed the connection); Start carries on once "
    "it is back"
)


def make_manager(tmp_path: Path, **settings: object) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings(**settings))  # type: ignore[arg-type]


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    return make_manager(tmp_path)


def robot_session(
    manager: SessionManager, *, auto_resume: bool = True, policy: str = "explore"
) -> tuple[Session, RobotLike]:
    """A simulated session whose link behaves as an EV3's: it can drop and come back."""
    config = SessionConfig(
        world_id="arena", particles=10, max_steps=10_000, policy=policy, auto_resume=auto_resume
    )
    session = manager.create(config)
    link = RobotLike(session.source.link, move_s=0.01, scan_s=0.01)
    session.source.link = link  # type: ignore[assignment]
    return session, link


async def until(condition: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.005)


def link_is_back(session: Session, link: RobotLike) -> None:
    """The link reconnects and says so from its own thread, as the EV3 link's channel does."""
    link.come_back()
    thread = threading.Thread(target=session.link_changed, args=(True, None))
    thread.start()
    thread.join()


def stored_error(manager: SessionManager, session: Session) -> str | None:
    record = manager.storage.get_session(session.id)
    assert record is not None
    return record.error


def test_a_session_that_lost_its_link_while_running_runs_on_when_it_is_back(
    manager: SessionManager,
) -> None:
    session, link = robot_session(manager)

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps >= 2)
        link.drop()
        await until(lambda: session.state is SessionState.DISCONNECTED)
        assert session.error == LOST
        assert stored_error(manager, session) == LOST
        await asyncio.sleep(0.1)
        assert session.state is SessionState.DISCONNECTED  # nothing happens while it is down
        steps = session.steps
        link_is_back(session, link)
        await until(lambda: session.state is SessionState.RUNNING)
        assert session.error is None  # the stale error goes with the state
        assert stored_error(manager, session) is None
        await until(lambda: session.steps > steps)  # it really runs on
        await session.stop()

    asyncio.run(scenario())


def test_without_auto_resume_it_waits_for_start(manager: SessionManager) -> None:
    session, link = robot_session(manager, auto_resume=False)
    assert session.record().settings["auto_resume"] is False  # kept in the settings

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps >= 2)
        link.drop()
        await until(lambda: session.state is SessionState.DISCONNECTED)
        assert session.error == LOST_NO_RESUME
        link_is_back(session, link)
        await asyncio.sleep(0.2)
        assert session.state is SessionState.DISCONNECTED
        await session.start()
        assert session.state is SessionState.RUNNING and session.error is None
        await session.stop()

    asyncio.run(scenario())


def test_auto_resume_is_on_by_default_and_stored() -> None:
    assert SessionConfig().auto_resume is True
    assert SessionConfig.from_json({"world_id": "arena"}).auto_resume is True  # older records


def test_a_step_by_hand_that_lost_the_link_does_not_start_the_session(
    manager: SessionManager,
) -> None:
    session, link = robot_session(manager)

    async def scenario() -> None:
        await session.step()
        link.drop()
        await session.step()
        assert session.state is SessionState.DISCONNECTED
        assert session.error == LOST_NO_RESUME  # it was not running: Start goes on
        link_is_back(session, link)
        await asyncio.sleep(0.2)
        assert session.state is SessionState.DISCONNECTED
        await session.step()
        assert session.state is SessionState.PAUSED and session.error is None

    asyncio.run(scenario())


def test_a_robot_that_said_no_is_not_resumed(manager: SessionManager) -> None:
    session, link = robot_session(manager)

    def broken_scan() -> None:
        raise LinkError("EV3 scan failed: the sensor is unplugged")

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps >= 1)
        link.scan = broken_scan  # type: ignore[method-assign,assignment]
        await until(lambda: session.state is SessionState.DISCONNECTED)
        assert session.error == "EV3 scan failed: the sensor is unplugged"
        session.link_changed(True, None)  # the link never went: this changes nothing
        await asyncio.sleep(0.2)
        assert session.state is SessionState.DISCONNECTED

    asyncio.run(scenario())


def test_stop_clears_the_lost_link_error(manager: SessionManager) -> None:
    session, link = robot_session(manager)

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps >= 1)
        link.drop()
        await until(lambda: session.state is SessionState.DISCONNECTED)
        await session.stop()
        assert (session.state, session.error) == (SessionState.FINISHED, None)
        assert stored_error(manager, session) is None
        link_is_back(session, link)
        await asyncio.sleep(0.1)
        assert session.state is SessionState.FINISHED  # a stopped session stays stopped

    asyncio.run(scenario())


def test_the_running_limit_holds_for_a_session_that_would_run_on(tmp_path: Path) -> None:
    manager = make_manager(tmp_path, max_running_sessions=1)
    session, link = robot_session(manager)
    other = manager.create(SessionConfig(world_id="arena", particles=10, policy="teleop"))

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps >= 1)
        link.drop()
        await until(lambda: session.state is SessionState.DISCONNECTED)
        await manager.control(other.id, "start")  # takes the one place meanwhile
        link_is_back(session, link)
        await until(lambda: session.error != LOST)
        assert session.state is SessionState.DISCONNECTED
        assert session.error == (
            "the link to the EV3 is back, but the session cannot run on by itself: 1 sessions "
            "are running, the limit; pause or stop one first, then Start carries on"
        )
        await other.stop()

    asyncio.run(scenario())


def test_stop_lets_a_robot_go_at_once_even_during_a_long_command(
    manager: SessionManager,
) -> None:
    session, link = robot_session(manager, policy="teleop")
    link.move_s = 5.0
    session.source.kind = "ev3"  # a real robot: it is let go when the session ends
    taken: dict[str, float] = {}

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps >= 1)
        session.teleop("forward")
        await until(link.moving.is_set)
        started = time.monotonic()
        await session.stop()
        taken["stop"] = time.monotonic() - started

    asyncio.run(scenario())
    assert taken["stop"] < 1.0  # not the 5 s the move would have taken
    assert link.closed and link.count("close") == 1
    assert (session.state, session.error) == (SessionState.FINISHED, None)
    assert session.record().finish_reason == "stopped"


def test_a_run_that_ends_by_itself_lets_its_robot_go(manager: SessionManager) -> None:
    config = SessionConfig(world_id="arena", particles=10, max_steps=2, policy="explore")
    session = manager.create(config)
    link = RobotLike(session.source.link)
    session.source.link = link  # type: ignore[assignment]
    session.source.kind = "ev3"
    session.step_blocking()
    assert not link.closed
    session.step_blocking()  # the step limit
    assert session.state is SessionState.FINISHED and link.closed
