"""A mirror LiveView (the server's copy of a worker's view) fed with what the original's
``changes_since`` and history give holds what the original holds, whatever it was fed in
between: as many steps per change as a batch of steps in a worker takes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from backend.bench.step_gil import open_run
from backend.service.live_view import Cursor, LiveView
from backend.service.session_state import SessionState


def test_a_mirror_fed_with_the_changes_holds_what_the_original_holds(tmp_path: Path) -> None:
    run = open_run(tmp_path, "office", seed=2)
    original = run.view
    mirror = LiveView(original.tile_size, original.resolution_m)
    cursor = Cursor()
    last_step = -1
    viewer = Cursor()  # a viewer of the mirror, served as the server serves it
    for batch in (1, 3, 1, 7, 2, 12, 1):
        for _ in range(batch):
            run.step(SessionState.RUNNING)
        run.publish_tiles()
        changes = original.changes_since(cursor)
        assert changes is not None
        cursor = changes.cursor
        rows = original.history.rows(since=last_step)
        last_step = int(rows[-1][0])
        mirror.apply_changes(changes, rows)
        seen = mirror.changes_since(viewer)
        assert seen is not None and not (seen.full and viewer.epoch != -1)
        viewer = seen.cursor
    assert mirror.tiles().keys() == original.tiles().keys()
    for key, cells in original.tiles().items():
        np.testing.assert_array_equal(mirror.tiles()[key], cells)
    assert mirror.known_area_m2() == original.known_area_m2()
    ours, theirs = mirror.changes_since(Cursor()), original.changes_since(Cursor())
    assert ours is not None and theirs is not None
    np.testing.assert_array_equal(ours.trajectory, theirs.trajectory)
    np.testing.assert_array_equal(ours.odometry_trajectory, theirs.odometry_trajectory)
    np.testing.assert_array_equal(ours.truth_trajectory, theirs.truth_trajectory)
    assert ours.latest is not None and theirs.latest is not None
    assert ours.latest.step == theirs.latest.step
    np.testing.assert_array_equal(ours.latest.particles, theirs.latest.particles)
    assert ours.stats == theirs.stats
    assert mirror.history.columns() == original.history.columns()
    assert len(mirror.history) == run.steps
