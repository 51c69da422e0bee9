"""Snapshots off the answer path: a pause answers before the map files are written, the files
land afterwards exactly as the offline runner exports the session's log, a resume right
after a pause does not get into them, and a server shutdown still writes them."""

from __future__ import annotations

import asyncio
import json
import threading
from pathlib import Path
from typing import Any

import pytest

from backend.cli import main as cli
from backend.service import snapshots
from backend.service.config import ServiceSettings
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue
from backend.slam.grid_map import OccupancyGrid

MAP_FILES = ("map.pgm", "map.yaml", "map.png", "map.npy", "map_quadtree.pickle", "trajectory.csv")
LIMIT_S = 30.0  # a control that has not answered by then waits for something it should not


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings(snapshot_interval_s=60))


def wall_follower(manager: SessionManager) -> Session:
    config = SessionConfig(
        world_id="arena", policy="wall-follow", particles=20, max_steps=100_000, seed=3
    )
    return manager.create(config)


class HeldSaves:
    """snapshots.write_snapshot, holding every save until released; records what it saved."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.release = threading.Event()
        self.saved: list[tuple[OccupancyGrid, dict[str, Any], bool]] = []
        self.waiting = threading.Event()
        real = snapshots.write_snapshot

        def held(folder: Path, grid: OccupancyGrid, stats: dict[str, Any], **kw: Any) -> float:
            self.waiting.set()
            assert self.release.wait(LIMIT_S), "the test never released the save"
            self.saved.append((grid, stats, kw["with_quadtree"]))
            return real(folder, grid, stats, **kw)

        monkeypatch.setattr(snapshots, "write_snapshot", held)


def offline_export(log: Path, out: Path, session: Session) -> dict[str, bytes]:
    """What ``python -m backend slam`` writes for the session's log, with its settings."""
    config = session.config
    assert cli(["slam", str(log), "--out", str(out), "--particles", str(config.particles),
                "--seed", str(config.seed)]) == 0  # fmt: skip
    return {name: (out / name).read_bytes() for name in MAP_FILES}


def files(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in MAP_FILES}


async def run_until(session: Session, steps: int) -> None:
    while session.steps < steps:
        await asyncio.sleep(0.005)


def test_a_pause_answers_before_the_files_and_they_land_as_the_offline_export(
    manager: SessionManager, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    session = wall_follower(manager)
    saves = HeldSaves(monkeypatch)
    folder = manager.storage.session_map_dir(session.id)

    async def scenario() -> None:
        await session.start()
        await run_until(session, 25)
        # The save is held: a pause that waited for the files would not answer.
        await asyncio.wait_for(session.pause(), LIMIT_S)
        assert session.state == "paused"
        stored = manager.storage.get_session(session.id)
        assert stored is not None and (stored.state, stored.steps) == ("paused", session.steps)
        assert session.snapshot_at is None and not (folder / "map.pgm").exists()
        assert await asyncio.to_thread(saves.waiting.wait, LIMIT_S)  # the map was read
        assert session.saving_map  # the record says so, and a download waits for it:
        download = asyncio.ensure_future(session.map_files_ready())
        await asyncio.sleep(0.05)
        assert not download.done()
        saves.release.set()
        await asyncio.wait_for(download, LIMIT_S)
        assert (folder / "map.pgm").is_file() and not session.saving_map
        await asyncio.wait_for(session.wait_stopped(), LIMIT_S)

    asyncio.run(scenario())
    assert session.snapshot_at is not None
    stats = json.loads((folder / "stats.json").read_text())
    assert stats["steps"] == session.steps and stats["saved_at"] == session.snapshot_at
    log = manager.storage.session_log_path(session.id)
    assert files(folder) == offline_export(log, tmp_path / "offline", session)
    # The live map is the rebuilt one too: viewers see what the files hold.
    grid, _, final = saves.saved[-1]
    assert final and (grid.log_odds == session.engine.best_map(rebuild=False).log_odds).all()


def test_a_resume_right_after_a_pause_waits_for_the_map_to_be_read_and_stays_out_of_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A periodic snapshot's save is held, so the pause's snapshot waits its turn before it
    reads the run; a resume meanwhile must not step before that read."""
    storage = Storage(tmp_path / "data")
    manager = SessionManager(
        storage, WorldCatalogue(storage), ServiceSettings(snapshot_interval_s=0.01)
    )
    session = wall_follower(manager)
    saves = HeldSaves(monkeypatch)
    folder = storage.session_map_dir(session.id)

    async def scenario() -> int:
        await session.start()
        assert await asyncio.to_thread(saves.waiting.wait, LIMIT_S)  # a periodic save, held
        await run_until(session, 20)
        await session.pause()
        paused_at = session.steps
        await session.start()  # the pause's snapshot has not read the run yet
        await asyncio.sleep(0.2)
        assert session.steps == paused_at  # nothing steps until it has
        saves.release.set()
        await run_until(session, paused_at + 10)
        await session.pause()
        await asyncio.wait_for(session.wait_stopped(), LIMIT_S)
        return paused_at

    paused_at = asyncio.run(scenario())
    finals = [(grid, stats) for grid, stats, final in saves.saved if final]
    assert [stats["steps"] for _, stats in finals] == [paused_at, session.steps]
    steps_saved = [stats["steps"] for _, stats, _ in saves.saved]
    assert steps_saved == sorted(steps_saved)  # in the order they were read
    # The files are the last snapshot's, whole, as the offline runner exports the log ...
    assert json.loads((folder / "stats.json").read_text())["steps"] == session.steps
    log = storage.session_log_path(session.id)
    assert files(folder) == offline_export(log, tmp_path / "offline", session)
    # ... and the pause's was what it exports for the scans up to the pause.
    cut = tmp_path / "cut.jsonl"
    cut.write_text("".join(log.read_text().splitlines(keepends=True)[: paused_at + 1]))
    offline = offline_export(cut, tmp_path / "offline_cut", session)
    exported = snapshots.export_files(finals[0][0])
    assert {name: exported[name] for name in MAP_FILES} == offline


def test_stopping_the_server_writes_the_final_files_of_a_running_session(
    manager: SessionManager, tmp_path: Path
) -> None:
    session = wall_follower(manager)
    folder = manager.storage.session_map_dir(session.id)

    async def scenario() -> None:
        await session.start()
        await run_until(session, 30)
        await asyncio.wait_for(manager.shutdown(), LIMIT_S)

    asyncio.run(scenario())
    assert session.closed and session.state == "paused"
    stats = json.loads((folder / "stats.json").read_text())
    assert stats["steps"] == session.steps
    log = manager.storage.session_log_path(session.id)
    assert files(folder) == offline_export(log, tmp_path / "offline", session)


def test_a_snapshot_cancelled_before_a_worker_began_it_does_not_hold_up_close(
    manager: SessionManager,
) -> None:
    """A server shutting down may cancel a snapshot's task before it reaches a worker; its
    count must end all the same, or closing the session would wait for it for ever."""
    session = wall_follower(manager)

    async def cancelled_at_once() -> None:
        session._snapshot_later(final=False)
        (job,) = session._snapshot_jobs
        job.cancel()  # before the event loop ever ran it
        with pytest.raises(asyncio.CancelledError):
            await job

    asyncio.run(cancelled_at_once())
    assert session._snapshots.wait_idle(timeout_s=5.0), "the cancelled job still counts"
    session.close()
