"""When a run hands the live map's tiles to its viewers: at most every TILE_PULL_INTERVAL_S
while steps come fast (the tiles cost more than a step), and at once after a step that may
be the last for a while; whatever the steps in between, the viewers' copy is the engine's map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.explore.actions import Action, Move, Rotate
from backend.explore.slam_view import SlamView
from backend.links.sim_link import open_sim_link
from backend.service import session_run
from backend.service.session_run import SessionConfig, SessionRun, Source
from backend.service.session_state import SessionState
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world
from backend.slam.live_map import ChangedTile
from backend.slam.observation import Observation


class Scripted:
    """Moves while it has them, then waits (no moves), as a teleop run between keys."""

    needs_map = False

    def __init__(self, moves: list[list[Action]]) -> None:
        self.moves = moves

    def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
        return self.moves.pop(0) if self.moves else []


def arena_run(tmp_path: Path, policy: Scripted) -> SessionRun:
    world = load_world(BUNDLED_WORLDS_DIR / "arena.yaml")
    link = open_sim_link(world, seed=2)
    source = Source(link=link, policy=policy, world=world, world_id="arena")
    config = SessionConfig(world_id="arena", particles=10, seed=2)
    return SessionRun("s1", config, source, tmp_path / "log.jsonl")


def assert_view_is_the_engine_map(run: SessionRun) -> None:
    engine = {(t.tx, t.ty): t.cells for t in run.engine.full_map_tiles()}
    shown = run.view.tiles()
    assert engine.keys() <= shown.keys()
    for key, cells in shown.items():
        np.testing.assert_array_equal(cells, engine.get(key, np.full_like(cells, 255)))


def test_fast_steps_pull_the_tiles_at_a_frame_rate_and_a_waiting_run_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(session_run, "TILE_PULL_INTERVAL_S", 3600.0)  # only the first is due
    pulls: list[int] = []
    run = arena_run(tmp_path, Scripted([[Rotate(0.5)], [Move(0.05)], [Rotate(-0.4)]]))
    engine_pull = run.engine.changed_tiles

    def counted() -> list[ChangedTile]:
        pulls.append(run.steps)
        return engine_pull()

    monkeypatch.setattr(run.engine, "changed_tiles", counted)
    for _ in range(3):
        run.step(SessionState.RUNNING)
    assert pulls == [1]  # the first step; the next two came within the interval
    assert run.view.tiles()  # the first scan's map is there
    run.step(SessionState.RUNNING)  # no moves left: the run waits, so the viewers see it now
    assert pulls == [1, 4]
    assert_view_is_the_engine_map(run)


def test_a_single_step_shows_its_map_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(session_run, "TILE_PULL_INTERVAL_S", 3600.0)
    run = arena_run(tmp_path, Scripted([[Move(0.05)]] * 5))
    for _ in range(3):
        run.step(SessionState.PAUSED)  # the step control: the run stands still after it
        assert_view_is_the_engine_map(run)
