"""Particle trajectories through resampling: each step stores poses and parents, not whole paths.

In FastSLAM every particle stands for a whole path. Copying paths on every
resampling would cost O(steps) per particle; instead each step keeps the
particles' poses and, for each particle, the index of the particle of the
previous step it descends from. A path is read by walking the parents back
(``path``, for exports). The live view follows the best particle's path as it
changes: ``revise`` walks back only until the new lineage meets the one read
before, which after resampling is a few dozen steps at most.
"""

from __future__ import annotations

import numpy as np


class AncestryTrajectories:
    """Poses ``(N, 3)`` per processed step with parent indices into the step before."""

    def __init__(self) -> None:
        self._poses: list[np.ndarray] = []
        self._parents: list[np.ndarray | None] = []

    def __len__(self) -> int:
        return len(self._poses)

    def append(self, poses: np.ndarray, parents: np.ndarray | None) -> None:
        """Record a step; ``parents[i]`` is the previous-step index of particle i (None: identity)."""
        self._poses.append(np.array(poses, dtype=np.float64))
        self._parents.append(None if parents is None else np.array(parents, dtype=np.int64))

    def path(self, particle: int) -> np.ndarray:
        """The poses ``(steps, 3)`` of one particle's ancestry, oldest first."""
        steps = len(self._poses)
        out = np.empty((steps, 3))
        index = particle
        for k in range(steps - 1, -1, -1):
            out[k] = self._poses[k][index]
            parents = self._parents[k]
            if parents is not None:
                index = int(parents[index])
        return out

    def revise(self, particle: int, indices: list[int]) -> int:
        """Make ``indices`` (the particle index at each step of a path read before) the
        ancestry of ``particle`` at the latest step; returns the first step that changed.

        Two lineages that pass through the same particle at some step share every step
        before it, so the walk stops there."""
        steps = len(self._poses)
        del indices[steps:]
        tail: list[int] = []
        index = particle
        k = steps - 1
        while k >= 0 and not (k < len(indices) and indices[k] == index):
            tail.append(index)
            parents = self._parents[k]
            if parents is not None:
                index = int(parents[index])
            k -= 1
        first = k + 1
        indices[first:] = tail[::-1]
        return first

    def poses_at(self, indices: list[int], first: int) -> np.ndarray:
        """Poses ``(steps - first, 3)`` of the path ``indices`` from step ``first`` on."""
        return np.array(
            [self._poses[k][indices[k]] for k in range(first, len(indices))], dtype=np.float64
        ).reshape(-1, 3)
