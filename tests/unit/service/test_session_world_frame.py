"""A simulated session maps in the world frame, and a replay of its log does too."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from backend.logs.open_log import open_log
from backend.service.config import ServiceSettings
from backend.service.session import Session
from backend.service.session_manager import SessionManager
from backend.service.session_run import SessionConfig
from backend.service.storage import Storage
from backend.service.worlds import WorldCatalogue
from backend.sim.world import World


@pytest.fixture
def manager(tmp_path: Path) -> SessionManager:
    storage = Storage(tmp_path / "data")
    return SessionManager(storage, WorldCatalogue(storage), ServiceSettings())


def run_to_the_end(session: Session, limit: int = 1000) -> None:
    for _ in range(limit):
        if not session.state.active:
            return
        session.step_blocking()
    raise AssertionError(f"the session is still {session.state} after {limit} steps")


def first_trajectory_row(manager: SessionManager, session: Session) -> list[float]:
    lines = (manager.storage.session_map_dir(session.id) / "trajectory.csv").read_text()
    return [float(v) for v in lines.splitlines()[1].split(",")[1:]]


def share_near_walls(world: World, points_m: np.ndarray, within_m: float = 0.03) -> float:
    """Share of world points within ``within_m`` of a wall pixel of the world image."""
    distance_m = ndimage.distance_transform_edt(~world.occupied) * world.resolution_m
    rows, cols = world.cell_of(points_m[:, 0], points_m[:, 1])
    inside = (rows >= 0) & (rows < world.rows) & (cols >= 0) & (cols < world.cols)
    near = np.zeros(len(points_m), dtype=bool)
    near[inside] = distance_m[rows[inside], cols[inside]] <= within_m
    return float(near.mean())


def test_a_simulated_session_maps_in_the_world_frame(manager: SessionManager) -> None:
    """The labyrinth starts facing +y (90°): a map in the frame of the first pose would lie
    turned by a quarter on the image."""
    config = SessionConfig(
        world_id="labyrinth", particles=20, max_steps=60, seed=2, policy="wall-follow"
    )
    session = manager.create(config)
    world = session.source.world
    assert world is not None and abs(world.start.theta) > 1.0
    run_to_the_end(session)
    assert session.engine.start_pose == world.start
    np.testing.assert_allclose(first_trajectory_row(manager, session), world.start, atol=1e-12)
    placement = session.world_placement()
    assert placement is not None and placement["map_to_world"] == [0.0, 0.0, 0.0]
    # The truth needs no placing: the estimate is compared with it as it is.
    *_, last = open_log(manager.storage.session_log_path(session.id)).steps
    truth = last.truth
    assert truth is not None
    best = session.engine.best_trajectory()[-1]
    assert session.stats()["position_error_m"] == pytest.approx(
        float(np.hypot(best[1] - truth.x, best[2] - truth.y)), abs=1e-9
    )
    assert session.stats()["position_error_m"] < 0.1
    # The map's walls lie on the image's walls.
    occupied = session.engine.best_map().occupied_points_m()
    assert len(occupied) > 200 and share_near_walls(world, occupied) > 0.9
    # The session's log says where it started, for a replay.
    assert open_log(manager.storage.session_log_path(session.id)).header.start_pose == world.start


def test_a_replay_maps_in_the_frame_its_log_records(manager: SessionManager) -> None:
    live = manager.create(
        SessionConfig(
            world_id="labyrinth", particles=20, max_steps=30, seed=2, policy="wall-follow"
        )
    )
    run_to_the_end(live)
    world = live.source.world
    assert world is not None
    replay = manager.create(SessionConfig(log_id=live.id, particles=20, seed=2))
    run_to_the_end(replay)
    assert replay.source.kind == "replay" and replay.engine.start_pose == world.start
    np.testing.assert_allclose(first_trajectory_row(manager, replay), world.start, atol=1e-12)
    np.testing.assert_array_equal(
        replay.engine.best_map().log_odds, live.engine.best_map().log_odds
    )
    placement = replay.world_placement()
    assert placement is not None and placement["map_to_world"] == [0.0, 0.0, 0.0]
    assert open_log(manager.storage.session_log_path(replay.id)).header.start_pose == world.start


def test_a_log_without_its_start_maps_from_the_origin(manager: SessionManager) -> None:
    """Logs recorded before the header had ``start``: the map frame is the first pose, and the
    world (if known) is placed under it by the world's start pose."""
    live = manager.create(
        SessionConfig(
            world_id="labyrinth", particles=20, max_steps=20, seed=2, policy="wall-follow"
        )
    )
    run_to_the_end(live)
    path = manager.storage.session_log_path(live.id)
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    del header["start"]
    old_log = "\n".join([json.dumps(header), *lines[1:]]) + "\n"
    log_id = manager.add_log(old_log.encode(), "old.jsonl")
    replay = manager.create(SessionConfig(log_id=log_id, particles=20, seed=2))
    run_to_the_end(replay)
    world = replay.source.world
    assert world is not None
    assert replay.engine.start_pose == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(first_trajectory_row(manager, replay), [0.0, 0.0, 0.0])
    placement = replay.world_placement()
    assert placement is not None
    np.testing.assert_allclose(placement["map_to_world"], world.start)
    assert replay.stats()["position_error_m"] < 0.1
