"""Teleop in a running session on a robot whose commands take time (a real EV3: seconds per
move and scan): a new command replaces the one waiting, ``stop`` brakes at once, a key
held down (the dashboard repeats it) books no more driving, and ``stats.teleop`` says
what waits and what plays."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from backend.explore.teleop import command_for_key
from backend.service.config import ServiceSettings
from backend.service.live_view import Cursor
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue
from tests.support.robot_links import RobotLike

MOVE_S = 0.15
SCAN_S = 0.15


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings())


def teleop_session(
    manager: SessionManager, move_s: float = MOVE_S, scan_s: float = SCAN_S
) -> tuple[Session, RobotLike]:
    config = SessionConfig(world_id="arena", particles=10, max_steps=1000, policy="teleop")
    session = manager.create(config)
    link = RobotLike(session.source.link, move_s=move_s, scan_s=scan_s)
    session.source.link = link  # type: ignore[assignment]
    return session, link


async def until(condition: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.005)


def teleop_stats(session: Session) -> dict[str, object]:
    stats: dict[str, object] = session.stats()["teleop"]
    return stats


async def idle(session: Session) -> None:
    """Wait until the robot has played everything and stands."""
    await until(
        lambda: (
            teleop_stats(session)["playing"] is None
            and teleop_stats(session)["pending"] is None
            and teleop_stats(session)["phase"] is None
        )
    )


def test_presses_while_a_command_plays_book_one_more_command_not_one_each(
    manager: SessionManager,
) -> None:
    session, link = teleop_session(manager)

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps == 1)
        await idle(session)
        session.teleop("w")
        await until(link.moving.is_set)
        for key in ("w", "w", "a", "w", "w", "d", "a", "right"):  # eight quick presses
            session.teleop(key)
            assert teleop_stats(session)["pending"] == command_for_key(key)
        assert teleop_stats(session)["playing"] == "forward"
        await idle(session)
        await session.stop()

    asyncio.run(scenario())
    # The one that played finished, then only the latest one waiting played.
    assert (link.count("move"), link.count("rotate")) == (1, 1)


def test_the_stats_say_what_plays_for_how_long(manager: SessionManager) -> None:
    session, link = teleop_session(manager)
    seen: dict[str, dict[str, object]] = {}

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps == 1)
        await idle(session)
        assert teleop_stats(session) == {
            "pending": None,
            "playing": None,
            "busy_s": 0.0,
            "last_s": None,
            "phase": None,
        }
        session.teleop("forward")
        assert teleop_stats(session)["pending"] == "forward"
        changes = session.view.changes_since(Cursor())  # what the status frames carry
        assert changes is not None and changes.stats["teleop"]["pending"] == "forward"
        await until(link.moving.is_set)
        seen["moving"] = teleop_stats(session)
        changes = session.view.changes_since(Cursor())
        assert changes is not None and changes.stats["teleop"]["playing"] == "forward"
        await until(link.scanning.is_set)
        await asyncio.sleep(SCAN_S / 2)
        seen["scanning"] = teleop_stats(session)
        await idle(session)
        seen["done"] = teleop_stats(session)
        await session.stop()

    asyncio.run(scenario())
    assert seen["moving"]["playing"] == "forward" and seen["moving"]["phase"] == "moving"
    assert seen["moving"]["pending"] is None
    # The scan after the move still belongs to the command: the robot is busy with it.
    assert seen["scanning"]["playing"] == "forward" and seen["scanning"]["phase"] == "scanning"
    assert float(seen["scanning"]["busy_s"]) >= MOVE_S  # type: ignore[arg-type]
    assert seen["done"]["playing"] is None and seen["done"]["busy_s"] == 0.0
    assert float(seen["done"]["last_s"]) >= MOVE_S + SCAN_S  # type: ignore[arg-type]


def test_only_teleop_sessions_report_teleop(manager: SessionManager) -> None:
    session = manager.create(SessionConfig(world_id="arena", particles=10, policy="explore"))
    assert "teleop" not in session.stats()


def test_stop_brakes_a_move_at_once_without_waiting_for_the_step(
    manager: SessionManager,
) -> None:
    session, link = teleop_session(manager, move_s=5.0)
    timings: dict[str, float] = {}

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps == 1)
        await idle(session)
        session.teleop("forward")
        await until(link.moving.is_set)
        session.teleop("forward")  # waits behind the long move
        started = time.monotonic()
        session.teleop("stop")
        timings["answer"] = time.monotonic() - started  # the event loop was not held up
        await until(lambda: not link.moving.is_set(), timeout_s=1.0)
        timings["braked"] = time.monotonic() - started
        await idle(session)
        await session.stop()

    asyncio.run(scenario())
    assert timings["answer"] < 0.05
    assert timings["braked"] < 0.5  # not the 5 s the move would have taken
    assert link.count("stop") >= 1
    assert link.count("move") == 1  # the command waiting was dropped


def test_stop_while_scanning_lets_the_scan_finish_and_drops_what_waits(
    manager: SessionManager,
) -> None:
    session, link = teleop_session(manager, scan_s=0.3)

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps == 1)
        await idle(session)
        session.teleop("forward")
        await until(link.moving.is_set)
        await until(link.scanning.is_set)  # the scan after the move
        session.teleop("left")
        session.teleop("stop")
        assert teleop_stats(session)["pending"] is None
        await idle(session)
        await session.stop()

    asyncio.run(scenario())
    assert link.count("stop") == 0  # nothing turned the wheels: the scan was not cut
    assert (link.count("move"), link.count("rotate")) == (1, 0)


def test_a_key_held_down_drives_on_but_never_piles_up_and_stop_ends_it(
    manager: SessionManager,
) -> None:
    session, link = teleop_session(manager, move_s=0.05, scan_s=0.15)
    held_s = 1.5
    pending_seen: set[object] = set()

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps == 1)
        await idle(session)
        started = time.monotonic()
        while time.monotonic() - started < held_s:  # the dashboard repeats the key
            session.teleop("w")
            pending_seen.add(teleop_stats(session)["pending"])
            assert session.source.policy.pending <= 1  # type: ignore[union-attr]
            await asyncio.sleep(0.02)
        session.teleop("stop")  # the key is let go
        released = time.monotonic()
        moves = link.count("move")
        await idle(session)
        assert time.monotonic() - released < 0.6  # at most the scan after the last move
        assert link.count("move") == moves  # nothing more drove after the release
        await session.stop()

    asyncio.run(scenario())
    per_command_s = 0.05 + 0.15
    # It drove all along while held, one command after the other, and no more than that.
    assert held_s / per_command_s - 3 <= link.count("move") <= held_s / per_command_s + 2
    assert pending_seen <= {"forward", None}
    assert link.count("stop") <= 2


def test_a_command_after_a_stop_plays(manager: SessionManager) -> None:
    session, link = teleop_session(manager, scan_s=0.3)

    async def scenario() -> None:
        await session.start()
        await until(lambda: session.steps == 1)
        await idle(session)
        session.teleop("forward")
        await until(link.scanning.is_set)  # the scan before "forward" is played
        session.teleop("stop")  # drops "forward"
        session.teleop("left")  # and this one plays
        await idle(session)
        await session.stop()

    asyncio.run(scenario())
    assert (link.count("move"), link.count("rotate")) == (0, 1)
