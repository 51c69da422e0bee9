"""Particle trajectories through resampling: each step stores poses and parents, not whole paths.

In FastSLAM every particle stands for a whole path. Copying paths on every
resampling would cost O(steps) per particle; instead each step keeps the
particles' poses and, for each particle, the index of the particle of the
previous step it descends from. A path is read by walking the parents back,
which is needed only for exports.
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
