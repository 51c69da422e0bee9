import json
import struct

import numpy as np
import pytest

from backend.links.sim_link import open_sim_link
from backend.service.frames import (
    ALIGN,
    HEADER,
    MAGIC,
    PROTOCOL_VERSION,
    FrameError,
    decode_frame,
    encode_changes,
    encode_error,
    encode_frame,
    parse_client_message,
)
from backend.service.live_view import Cursor, LiveView
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world
from backend.slam.engine import SlamEngine, SlamEstimate
from backend.slam.live_map import ChangedTile
from backend.slam.pose import relative
from backend.slam.settings import SlamSettings


def estimates(
    count: int, seed: int = 0
) -> tuple[SlamEngine, list[SlamEstimate], list[list[ChangedTile]]]:
    """A short drive through the arena: forward and turning, so new tiles appear; each
    estimate with the tiles it changed (pulled after every step)."""
    link = open_sim_link(load_world(BUNDLED_WORLDS_DIR / "arena.yaml"), seed=seed)
    engine = SlamEngine(link.sensor, SlamSettings.for_sensor(link.sensor, particles=15, seed=seed))
    out, tiles = [], []
    for i in range(count):
        out.append(engine.update(link.scan()))
        tiles.append(engine.changed_tiles())
        link.move(0.05) if i % 3 else link.rotate(0.6)
    return engine, out, tiles


def test_round_trip_of_every_section_type() -> None:
    sections = {
        "a": np.arange(12, dtype=np.float32).reshape(3, 4),
        "b": np.array([[1.5, -2.25]], dtype=np.float64),
        "c": np.arange(5, dtype=np.int32),
        "d": np.arange(7, dtype=np.uint8).reshape(7, 1),
        "empty": np.zeros((0, 4), dtype=np.float32),
    }
    data = encode_frame("update", {"seq": 3, "text": "é"}, sections)
    magic, version, frame_type, _, meta_length, binary_offset = HEADER.unpack_from(data)
    assert (magic, version, frame_type) == (MAGIC, PROTOCOL_VERSION, 2)
    assert binary_offset % ALIGN == 0 and binary_offset >= HEADER.size + meta_length
    frame = decode_frame(data)
    assert frame.type == "update" and frame.meta["seq"] == 3 and frame.meta["text"] == "é"
    for name, array in sections.items():
        assert frame.sections[name].dtype == array.dtype
        np.testing.assert_array_equal(frame.sections[name], array)
    for entry in frame.meta["sections"]:
        assert entry["offset"] % ALIGN == 0


def test_decoder_rejects_what_is_not_a_frame() -> None:
    good = encode_error("x")
    with pytest.raises(FrameError, match="shorter"):
        decode_frame(good[:10])
    with pytest.raises(FrameError, match="magic"):
        decode_frame(b"NOPE" + good[4:])
    with pytest.raises(FrameError, match="version"):
        decode_frame(good[:4] + bytes([9]) + good[5:])
    with pytest.raises(FrameError, match="frame type"):
        decode_frame(good[:5] + bytes([77]) + good[6:])
    frame = encode_frame("update", {}, {"a": np.zeros(8, dtype=np.float32)})
    with pytest.raises(FrameError, match="outside"):
        decode_frame(frame[:-8])


def test_error_frame() -> None:
    frame = decode_frame(encode_error("bad message", status=422))
    assert frame.type == "error" and frame.meta["detail"] == "bad message"
    assert frame.meta["status"] == 422 and frame.sections == {}


def test_snapshot_then_updates_rebuild_the_engine_map() -> None:
    engine, steps, tiles = estimates(12)
    view = LiveView(engine.settings.tile_size_cells, engine.settings.resolution_m)
    rebuilt: dict[tuple[int, int], np.ndarray] = {}
    trajectory = np.zeros((0, 4))
    cursor = Cursor()
    frames = []
    for index, estimate in enumerate(steps):
        view.apply(estimate, truth_map=(0.0, 0.0, 0.0), tiles=tiles[index])
        if index % 4 != 3:  # a slow viewer: sends only every fourth step
            continue
        changes = view.changes_since(cursor)
        assert changes is not None
        frame = decode_frame(encode_changes(changes, "s1", world={"id": "arena"}))
        frames.append(frame)
        cursor = changes.cursor
        # The client's rule: rows from trajectory_from replace what it had from there on.
        assert frame.meta["trajectory_from"] <= len(trajectory)
        trajectory = np.vstack(
            [trajectory[: frame.meta["trajectory_from"]], frame.sections["trajectory"]]
        )
        assert frame.meta["trajectory_length"] == len(trajectory) == index + 1
        for (tx, ty), cells in zip(
            frame.sections["tile_xy"], frame.sections["tile_cells"], strict=True
        ):
            rebuilt[(int(tx), int(ty))] = cells
        assert frame.sections["particles"].shape == (15, 4)
        assert frame.sections["particles"].dtype == np.float32
        np.testing.assert_allclose(frame.sections["particles"], estimate.particles, rtol=1e-6)
        assert frame.meta["pose"] == pytest.approx(list(estimate.best_pose))
        assert frame.sections["scan"].shape == (36, 2)
    assert [f.type for f in frames] == ["snapshot", "update", "update"]
    assert frames[0].meta["world"] == {"id": "arena"} and "world" not in frames[1].meta
    assert view.changes_since(cursor) is None  # up to date: nothing to send

    expected = {(t.tx, t.ty): t.cells for t in engine.full_map_tiles()}
    assert expected.keys() <= rebuilt.keys()
    for key, cells in rebuilt.items():
        np.testing.assert_array_equal(cells, expected.get(key, np.full_like(cells, 255)))
    # The viewer holds the best particle's whole path, as the exports have it.
    np.testing.assert_allclose(trajectory, engine.best_trajectory())
    np.testing.assert_allclose(trajectory[-1, 1:], list(steps[-1].best_pose))


def test_an_update_coalesces_only_what_changed() -> None:
    engine, steps, tiles = estimates(8)
    view = LiveView(engine.settings.tile_size_cells, engine.settings.resolution_m)
    for estimate, changed_tiles in zip(steps[:6], tiles[:6], strict=True):
        view.apply(estimate, None, changed_tiles)
    first = view.changes_since(Cursor())
    assert first is not None and first.full
    view.apply(steps[6], None, tiles[6])
    view.apply(steps[7], None, tiles[7])
    update = view.changes_since(first.cursor)
    assert update is not None and not update.full
    changed = {(t.tx, t.ty) for t in tiles[6] + tiles[7]}
    assert {(t.tx, t.ty) for t in update.tiles} == changed
    assert update.trajectory_from <= 6 and update.trajectory_from + len(update.trajectory) == 8
    # The newest version of a tile wins.
    latest = {(t.tx, t.ty): t.cells for t in tiles[6]}
    latest.update({(t.tx, t.ty): t.cells for t in tiles[7]})
    for tile in update.tiles:
        np.testing.assert_array_equal(tile.cells, latest[(tile.tx, tile.ty)])


def test_a_viewer_is_sent_the_rows_a_new_best_particle_rewrote() -> None:
    """Rows rewritten behind the robot reach a viewer that already had them, and a viewer
    never receives rows it has and that did not change."""
    engine, steps, _ = estimates(30, seed=3)
    view = LiveView(engine.settings.tile_size_cells, engine.settings.resolution_m)
    view.apply(steps[0], None)
    first = view.changes_since(Cursor())
    assert first is not None
    cursor, client = first.cursor, first.trajectory
    resent_old_rows = 0
    for k, estimate in enumerate(steps[1:], start=1):
        view.apply(estimate, None)
        changes = view.changes_since(cursor)
        assert changes is not None
        assert changes.trajectory_from == min(estimate.path_from, len(client))
        resent_old_rows += len(client) - changes.trajectory_from
        client = np.vstack([client[: changes.trajectory_from], changes.trajectory])
        assert len(changes.truth_trajectory) == len(changes.trajectory)
        assert len(changes.odometry_trajectory) == len(changes.trajectory)
        cursor = changes.cursor
        assert len(client) == k + 1
    np.testing.assert_allclose(client, engine.best_trajectory())
    assert resent_old_rows > 0  # the best particle did switch to another lineage


def test_frames_carry_the_odometry_path_in_the_map_frame() -> None:
    """The dead-reckoning path, row for row with the estimate: the first odometry pose is the
    map frame's origin, so its rows are each step's odometry relative to the first."""
    link = open_sim_link(load_world(BUNDLED_WORLDS_DIR / "arena.yaml"), seed=4)
    engine = SlamEngine(link.sensor, SlamSettings.for_sensor(link.sensor, particles=5, seed=4))
    view = LiveView(engine.settings.tile_size_cells, engine.settings.resolution_m)
    observations = []
    for i in range(6):
        observations.append(link.scan())
        view.apply(engine.update(observations[-1]), None)
        link.move(0.05) if i % 2 else link.rotate(0.4)
    changes = view.changes_since(Cursor())
    assert changes is not None
    frame = decode_frame(encode_changes(changes, "s1", world=None))
    odometry = frame.sections["odometry_trajectory"]
    assert odometry.shape == (6, 2) and odometry.dtype == np.float64
    first = observations[0].odom
    expected = [tuple(relative(first, o.odom))[:2] for o in observations]
    np.testing.assert_allclose(odometry, expected, atol=1e-12)
    assert np.hypot(*odometry[-1]) > 0.05  # the robot did move


def test_a_status_change_alone_is_an_update_and_a_reset_a_snapshot() -> None:
    engine, steps, _ = estimates(2)
    view = LiveView(engine.settings.tile_size_cells, engine.settings.resolution_m)
    view.apply(steps[0], None)
    first = view.changes_since(Cursor())
    assert first is not None
    view.set_status("paused", {"steps": 1, "nan": float("nan")})
    update = view.changes_since(first.cursor)
    assert update is not None and not update.full and update.tiles == []
    frame = decode_frame(encode_changes(update, "s"))
    assert frame.meta["state"] == "paused" and frame.meta["stats"]["nan"] is None
    view.reset()
    again = view.changes_since(update.cursor)
    assert again is not None and again.full and again.tiles == [] and again.latest is None
    assert decode_frame(encode_changes(again, "s")).type == "snapshot"


def test_metadata_is_plain_json() -> None:
    data = encode_frame("snapshot", {"x": 1}, {})
    meta_length = struct.unpack_from("<I", data, 8)[0]
    assert json.loads(data[16 : 16 + meta_length])["type"] == "snapshot"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("not json", "not JSON"),
        ("[1, 2]", "JSON object"),
        ('{"type": "dance"}', "unknown message type"),
        ('{"type": "control"}', "action"),
        ('{"type": "teleop", "command": 3}', "command"),
    ],
)
def test_bad_client_messages_are_explained(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_client_message(text)


def test_good_client_messages() -> None:
    assert parse_client_message('{"type": "control", "action": "start"}')["action"] == "start"
    assert parse_client_message('{"type": "teleop", "command": "w"}')["command"] == "w"
