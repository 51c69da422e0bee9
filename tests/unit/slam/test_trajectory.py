"""Trajectories recovered through resampling from stored parents."""

from __future__ import annotations

import numpy as np

from backend.slam.trajectory import AncestryTrajectories


def test_path_follows_parents_back() -> None:
    history = AncestryTrajectories()
    history.append(np.array([[0, 0, 0], [1, 0, 0]], dtype=float), None)
    history.append(np.array([[1, 1, 0], [1, 2, 0]], dtype=float), np.array([1, 1]))  # both from 1
    history.append(np.array([[2, 2, 0], [3, 3, 0]], dtype=float), None)
    assert len(history) == 3
    np.testing.assert_array_equal(history.path(0)[:, 0], [1, 1, 2])
    np.testing.assert_array_equal(history.path(1)[:, :2], [[1, 0], [1, 2], [3, 3]])
