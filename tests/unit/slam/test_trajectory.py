"""Trajectories recovered through resampling from stored parents."""

from __future__ import annotations

import numpy as np

from backend.slam.trajectory import BLOCK_STEPS, AncestryTrajectories


def test_path_follows_parents_back() -> None:
    history = AncestryTrajectories()
    history.append(np.array([[0, 0, 0], [1, 0, 0]], dtype=float), None)
    history.append(np.array([[1, 1, 0], [1, 2, 0]], dtype=float), np.array([1, 1]))  # both from 1
    history.append(np.array([[2, 2, 0], [3, 3, 0]], dtype=float), None)
    assert len(history) == 3
    np.testing.assert_array_equal(history.path(0)[:, 0], [1, 1, 2])
    np.testing.assert_array_equal(history.path(1)[:, :2], [[1, 0], [1, 2], [3, 3]])


def test_revise_rewrites_only_the_steps_where_the_lineages_differ() -> None:
    """A random history with resampling: after every step, revising the path read before to
    a random particle gives exactly that particle's full path, and every step before the
    returned one is untouched."""
    rng = np.random.default_rng(4)
    history = AncestryTrajectories()
    indices: list[int] = []
    n = 6
    firsts = []
    for step in range(40):
        parents = None if step == 0 or rng.random() < 0.5 else rng.integers(0, n, n)
        history.append(rng.normal(size=(n, 3)), parents)
        particle = int(rng.integers(0, n))
        before = list(indices)
        first = history.revise(particle, indices)
        firsts.append(first)
        assert indices[:first] == before[:first]
        np.testing.assert_array_equal(history.poses_at(indices, 0), history.path(particle))
        np.testing.assert_array_equal(
            history.poses_at(indices, first), history.path(particle)[first:]
        )
    # The walk stops where the lineages meet, not always back at the start.
    assert any(first > 0 for first in firsts[10:])


def test_revise_with_the_same_particle_and_no_new_step_changes_nothing() -> None:
    history = AncestryTrajectories()
    history.append(np.zeros((3, 3)), None)
    history.append(np.ones((3, 3)), np.array([2, 2, 0]))
    indices: list[int] = []
    assert history.revise(1, indices) == 0 and indices == [2, 1]
    assert history.revise(1, indices) == 2 and indices == [2, 1]  # nothing changed: past the end
    assert history.revise(0, indices) == 1 and indices == [2, 0]  # 0 and 1 share step 0
    assert history.revise(2, indices) == 0 and indices == [0, 2]  # particle 2 descends from 0


def test_paths_longer_than_a_block_of_steps_read_the_same_after_every_switch() -> None:
    rng = np.random.default_rng(8)
    history = AncestryTrajectories()
    n = 4
    walked: list[np.ndarray] = []  # every particle's path, kept by hand
    for step in range(2 * BLOCK_STEPS + 37):
        parents = None if step == 0 or rng.random() < 0.3 else rng.integers(0, n, n)
        poses = rng.normal(size=(n, 3))
        history.append(poses, parents)
        before = [w.copy() for w in walked] if walked else [np.zeros((0, 3))] * n
        walked = [
            np.vstack([before[i if parents is None else int(parents[i])], poses[i]])
            for i in range(n)
        ]
        if step % 211 == 0 or step > 2 * BLOCK_STEPS:
            particle = int(rng.integers(0, n))
            np.testing.assert_array_equal(history.path(particle), walked[particle])
