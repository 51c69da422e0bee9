"""Simulated and replayed sessions in worker processes (``session_worker``): real processes
and pipes, compared with the same sessions run in the server's threads, which must give the
same steps, maps, figures, logs and files."""

from __future__ import annotations

import asyncio
import os
import shutil
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from backend.service.config import ServiceSettings
from backend.service.errors import ServiceError
from backend.service.live_view import UNKNOWN_CELL, Cursor
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.session_state import SessionState
from backend.service.session_worker import RemoteRun
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue

LIMIT_S = 60.0


def open_manager(data_dir: Path, processes: bool) -> SessionManager:
    storage = Storage(data_dir)
    settings = ServiceSettings(snapshot_interval_s=60, session_processes=processes)
    return SessionManager(storage, WorldCatalogue(storage), settings)


@pytest.fixture
def managers(tmp_path: Path) -> Iterator[tuple[SessionManager, SessionManager]]:
    """(worker processes, threads), each over its own data directory."""
    pair = (open_manager(tmp_path / "workers", True), open_manager(tmp_path / "threads", False))
    yield pair
    for manager in pair:
        asyncio.run(manager.shutdown())


CONFIG = SessionConfig(world_id="arena", policy="wall-follow", particles=20, max_steps=500, seed=3)


def worker_pid(session: Session) -> int:
    run = session._run
    assert isinstance(run, RemoteRun) and run.pid is not None
    return run.pid


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (ended, not yet reaped) has ended too
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def assert_same_map(one: Session, other: Session) -> None:
    """The same cells in both views; a tile missing in one is all unknown in the other (a
    view keeps every tile it was once sent, and steps send tiles at most every 50 ms, so
    which tiles were sent while still blank depends on the clock)."""
    ours, theirs = one.view.tiles(), other.view.tiles()
    size = one.view.tile_size
    unknown = np.full((size, size), UNKNOWN_CELL, dtype=np.uint8)
    assert ours, "no map"
    for key in ours.keys() | theirs.keys():
        np.testing.assert_array_equal(ours.get(key, unknown), theirs.get(key, unknown))


async def steps(session: Session, times: int) -> None:
    for _ in range(times):
        await session.step()
    await session.map_files_ready()


def log_steps(manager: SessionManager, session: Session) -> list[str]:
    """The session's log without its header (which names the session)."""
    lines = manager.storage.session_log_path(session.id).read_text().splitlines()
    return lines[1:]


def test_a_session_in_a_worker_maps_exactly_as_in_a_thread(
    managers: tuple[SessionManager, SessionManager],
) -> None:
    workers, threads = managers
    remote, local = workers.create(CONFIG), threads.create(CONFIG)
    assert remote.in_worker_process and not local.in_worker_process
    assert worker_pid(remote) != os.getpid() and alive(worker_pid(remote))

    async def scenario() -> None:
        for session in (remote, local):
            await steps(session, 12)

    asyncio.run(scenario())
    assert remote.steps == local.steps == 12
    assert remote.state is local.state is SessionState.PAUSED
    for name in ("position_error_m", "effective_sample_size", "coverage", "known_area_m2"):
        assert remote.stats()[name] == local.stats()[name], name
    assert log_steps(workers, remote) == log_steps(threads, local)
    # The server's mirror holds the worker's map and path, as a viewer rebuilds them.
    assert_same_map(remote, local)
    mirror, original = remote.view.changes_since(Cursor()), local.view.changes_since(Cursor())
    assert mirror is not None and original is not None
    np.testing.assert_array_equal(mirror.trajectory, original.trajectory)
    np.testing.assert_array_equal(mirror.truth_trajectory, original.truth_trajectory)
    assert mirror.latest is not None and original.latest is not None
    np.testing.assert_array_equal(mirror.latest.particles, original.latest.particles)
    remote_history, local_history = remote.view.history.columns(), local.view.history.columns()
    # measured by wall-clock times, or on the live tiles, which steps pull at most every 50 ms
    for name in ("scans_per_s", "coverage", "known_area_m2"):
        remote_history.pop(name), local_history.pop(name)
    assert remote_history == local_history
    # The snapshot written from the worker's map is the one written in the server.
    for name in ("map.npy", "map.pgm", "map.png", "map_quadtree.pickle", "trajectory.csv"):
        remote_file = workers.storage.session_map_dir(remote.id) / name
        local_file = threads.storage.session_map_dir(local.id) / name
        assert remote_file.read_bytes() == local_file.read_bytes(), name


def test_a_running_worker_steps_in_batches_and_pauses_stops_and_resets(
    managers: tuple[SessionManager, SessionManager],
) -> None:
    workers, _ = managers
    session = workers.create(CONFIG)

    async def scenario() -> None:
        await workers.control(session.id, "start")
        deadline = time.monotonic() + LIMIT_S
        while session.steps < 40 and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        await workers.control(session.id, "pause")
        paused_at = session.steps
        await asyncio.sleep(0.3)
        assert session.steps == paused_at and session.state is SessionState.PAUSED
        await session.map_files_ready()
        assert workers.storage.get_session(session.id).steps == paused_at  # type: ignore[union-attr]
        first = worker_pid(session)
        await workers.control(session.id, "reset")  # a new run: a new worker
        assert session.steps == 0 and worker_pid(session) != first
        deadline = time.monotonic() + LIMIT_S
        while alive(first) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        assert not alive(first)
        await workers.control(session.id, "step")
        await workers.control(session.id, "stop")
        await session.wait_stopped()

    asyncio.run(scenario())
    assert session.state is SessionState.FINISHED and session.steps == 1
    assert session.stats()["finish_reason"] == "stopped"


def test_a_goal_is_checked_and_driven_to_in_the_worker(
    managers: tuple[SessionManager, SessionManager],
) -> None:
    workers, threads = managers
    explore = SessionConfig(world_id="arena", policy="explore", particles=20, max_steps=500, seed=3)
    remote, local = workers.create(explore), threads.create(explore)
    refusals: dict[str, str] = {}

    async def scenario() -> None:
        for manager, session in ((workers, remote), (threads, local)):
            await steps(session, 3)
            with pytest.raises(ServiceError) as refused:
                await manager.control(session.id, "go_to", x=40.0, y=40.0)  # far outside the map
            assert refused.value.status == 422
            refusals[session.id] = refused.value.detail
            latest = session.view.changes_since(Cursor()).latest  # type: ignore[union-attr]
            assert latest is not None
            x, y, _ = latest.best_pose
            await manager.control(session.id, "go_to", x=x + 0.2, y=y)
            assert session.stats()["goal"]["status"] in ("driving", "arrived")
            await manager.control(session.id, "cancel_goal")
            await manager.control(session.id, "pause")

    asyncio.run(scenario())
    assert refusals[remote.id] == refusals[local.id]
    assert remote.stats()["goal"] == local.stats()["goal"]


def test_a_replay_in_a_worker_plays_the_log_to_its_end(
    managers: tuple[SessionManager, SessionManager],
) -> None:
    workers, _ = managers
    recorded = workers.create(SessionConfig(**{**CONFIG.to_json(), "max_steps": 15}))

    async def scenario() -> Session:
        await workers.control(recorded.id, "start")
        await recorded.wait_stopped()
        replay = workers.create(SessionConfig(log_id=recorded.id, particles=20, seed=3))
        assert replay.in_worker_process and replay.source.kind == "replay"
        await workers.control(replay.id, "start")
        await replay.wait_stopped()
        return replay

    replay = asyncio.run(scenario())
    assert recorded.state is SessionState.FINISHED and recorded.steps == 15
    assert replay.state is SessionState.FINISHED and replay.steps == 15
    assert replay.stats()["finish_reason"] == "end of log"
    assert replay.world_placement() is not None  # its world, from the log's header


def test_a_restart_rebuilds_the_session_in_a_worker(tmp_path: Path) -> None:
    data_dir = tmp_path / "data"
    first = open_manager(data_dir, True)
    session = first.create(CONFIG)
    asyncio.run(steps(session, 8))
    asyncio.run(first.shutdown())
    assert not alive(worker_pid(session))  # closed with the server
    shutil.copytree(data_dir, tmp_path / "copy")

    again, threads = open_manager(data_dir, True), open_manager(tmp_path / "copy", False)
    try:
        restored, local = again.get(session.id), threads.get(session.id)
        assert restored is not None and local is not None
        assert restored.in_worker_process and not local.in_worker_process
        assert restored.wait_rebuilt(LIMIT_S) and local.wait_rebuilt(LIMIT_S)
        assert restored.state is SessionState.PAUSED and restored.steps == 8
        assert "rebuilt from its log at step 8" in (restored.error or "")
        assert_same_map(restored, local)
        assert len(restored.view.history) == len(local.view.history) == 8  # a row a step
        asyncio.run(steps(restored, 2))
        assert restored.steps == 10
        assert len(again.storage.session_log_path(session.id).read_text().splitlines()) == 11
    finally:
        asyncio.run(again.shutdown())
        asyncio.run(threads.shutdown())


def test_a_worker_that_dies_fails_its_session_saying_so(
    managers: tuple[SessionManager, SessionManager],
) -> None:
    workers, _ = managers
    session = workers.create(CONFIG)
    asyncio.run(steps(session, 1))
    os.kill(worker_pid(session), signal.SIGKILL)

    async def scenario() -> None:
        await workers.control(session.id, "start")
        await asyncio.wait_for(session.wait_stopped(), LIMIT_S)  # the run loop ends by itself

    asyncio.run(scenario())
    assert session.state is SessionState.FAILED
    assert "worker process ended" in (session.error or "")


def test_teleop_sessions_stay_in_the_server(
    managers: tuple[SessionManager, SessionManager],
) -> None:
    workers, _ = managers
    teleop = workers.create(SessionConfig(**{**CONFIG.to_json(), "policy": "teleop"}))
    assert not teleop.in_worker_process and not isinstance(teleop._run, RemoteRun)
