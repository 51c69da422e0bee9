"""The coverage a session shows is the coverage of the map it lets you download."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from backend.service import session_run
from backend.service.config import ServiceSettings
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue
from backend.sim.coverage import reachable_floor
from backend.sim.world import World


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings())


def coverage_of_the_files(folder: Path, world: World, robot_radius_m: float) -> float:
    """The figure from map.pgm + map.yaml alone: each reachable floor cell's centre looked up
    in the PGM, placed by the YAML's origin and resolution (205 is unknown)."""
    pixels = np.asarray(Image.open(io.BytesIO((folder / "map.pgm").read_bytes())))
    placement = yaml.safe_load((folder / "map.yaml").read_text())
    x0, y0, _ = placement["origin"]
    res = placement["resolution"]
    floor = reachable_floor(world, robot_radius_m)
    x, y = floor.centres_m[:, 0], floor.centres_m[:, 1]
    cols = np.floor((x - x0) / res).astype(int)
    rows = pixels.shape[0] - 1 - np.floor((y - y0) / res).astype(int)
    inside = (rows >= 0) & (rows < pixels.shape[0]) & (cols >= 0) & (cols < pixels.shape[1])
    known = np.zeros(len(x), dtype=bool)
    known[inside] = pixels[rows[inside], cols[inside]] != 205
    return float(known.mean())


def step(session: Session, steps: int) -> None:
    for _ in range(steps):
        if session.state.active:
            session.step_blocking()


def test_the_coverage_shown_is_that_of_the_downloaded_map(manager: SessionManager) -> None:
    session = manager.create(
        SessionConfig(
            world_id="labyrinth", particles=30, max_steps=150, seed=1, policy="wall-follow"
        )
    )
    world = session.source.world
    assert world is not None
    radius_m = session.source.link.robot.radius_m
    folder = manager.storage.session_map_dir(session.id)
    # Paused halfway: the snapshot's stats.json and its map agree.
    step(session, 70)
    session.write_snapshot()
    halfway = json.loads((folder / "stats.json").read_text())["coverage"]
    assert halfway == session.stats()["coverage"]
    assert abs(halfway - coverage_of_the_files(folder, world, radius_m)) <= 0.01
    # At the end: the live figure, stats.json and the session record.
    step(session, 200)
    assert session.state == "finished"
    live = session.stats()["coverage"]
    from_files = coverage_of_the_files(folder, world, radius_m)
    assert abs(live - from_files) <= 0.01
    assert json.loads((folder / "stats.json").read_text())["coverage"] == live
    assert session.record().stats["coverage"] == live
    stored = manager.storage.get_session(session.id)
    assert stored is not None and stored.stats["coverage"] == live
    assert halfway < live < 1.0  # 150 scans of wall following do not see the whole labyrinth


def test_the_live_figure_is_measured_at_most_once_a_second(
    manager: SessionManager, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(session_run, "COVERAGE_INTERVAL_S", 3600.0)  # a slow machine's second
    session = manager.create(
        SessionConfig(world_id="arena", particles=10, max_steps=100, policy="wall-follow")
    )
    assert session.stats()["coverage"] == 0.0  # nothing mapped yet
    step(session, 1)
    first = session.stats()["coverage"]
    assert 0.0 < first < 1.0  # the first step measures
    step(session, 3)  # within the interval: the figure stands
    assert session.stats()["coverage"] == first
    session.write_snapshot()  # a snapshot measures again, on its own map
    assert session.stats()["coverage"] != first
    assert not math.isnan(session.stats()["coverage"])
