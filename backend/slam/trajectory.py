"""Particle trajectories through resampling: each step stores poses and parents, not whole paths.

In FastSLAM every particle stands for a whole path. Copying paths on every
resampling would cost O(steps) per particle; instead each step keeps the
particles' poses and, for each particle, the index of the particle of the
previous step it descends from. A path is read by walking the parents back.
``revise`` walks back only until the new lineage meets one read before, which
after resampling is a few dozen steps at most: the live view follows the best
particle's path that way, and ``path`` (exports, settling the free space) keeps
the lineage it read last, so reading the best path late in a long run costs
what changed since, not the whole run.

Steps are stored in blocks of ``BLOCK_STEPS`` so that a path is gathered with one
numpy index per block instead of one Python step per step, and a long run never
copies its whole history to grow.
"""

from __future__ import annotations

import numpy as np

BLOCK_STEPS = 1024


class AncestryTrajectories:
    """Poses ``(N, 3)`` per processed step with parent indices into the step before."""

    def __init__(self) -> None:
        self._pose_blocks: list[np.ndarray] = []  # (BLOCK_STEPS, N, 3) float64 each
        self._parent_blocks: list[np.ndarray] = []  # (BLOCK_STEPS, N) int64; identity: None
        self._steps = 0
        self._lineage: list[int] = []  # the particle index per step of the path read last

    def __len__(self) -> int:
        return self._steps

    def append(self, poses: np.ndarray, parents: np.ndarray | None) -> None:
        """Record a step; ``parents[i]`` is the previous-step index of particle i (None: identity)."""
        poses = np.asarray(poses, dtype=np.float64)
        n = poses.shape[0]
        row = self._steps % BLOCK_STEPS
        if row == 0:
            self._pose_blocks.append(np.empty((BLOCK_STEPS, n, 3), dtype=np.float64))
            self._parent_blocks.append(np.empty((BLOCK_STEPS, n), dtype=np.int64))
        self._pose_blocks[-1][row] = poses
        self._parent_blocks[-1][row] = np.arange(n) if parents is None else parents
        self._steps += 1

    def _parent(self, step: int, index: int) -> int:
        return int(self._parent_blocks[step // BLOCK_STEPS][step % BLOCK_STEPS, index])

    def path(self, particle: int) -> np.ndarray:
        """The poses ``(steps, 3)`` of one particle's ancestry, oldest first."""
        self.revise(particle, self._lineage)
        return self.poses_at(self._lineage, 0)

    def revise(self, particle: int, indices: list[int]) -> int:
        """Make ``indices`` (the particle index at each step of a path read before) the
        ancestry of ``particle`` at the latest step; returns the first step that changed.

        Two lineages that pass through the same particle at some step share every step
        before it, so the walk stops there."""
        steps = self._steps
        del indices[steps:]
        tail: list[int] = []
        index = particle
        k = steps - 1
        while k >= 0 and not (k < len(indices) and indices[k] == index):
            tail.append(index)
            index = self._parent(k, index)
            k -= 1
        first = k + 1
        indices[first:] = tail[::-1]
        return first

    def poses_at(self, indices: list[int], first: int) -> np.ndarray:
        """Poses ``(steps - first, 3)`` of the path ``indices`` from step ``first`` on."""
        end = len(indices)
        out = np.empty((max(end - first, 0), 3), dtype=np.float64)
        if end <= first:
            return out
        chosen = np.asarray(indices[first:], dtype=np.int64)
        step = first
        while step < end:
            block, row = divmod(step, BLOCK_STEPS)
            rows = min(BLOCK_STEPS - row, end - step)
            at = step - first
            out[at : at + rows] = self._pose_blocks[block][
                np.arange(row, row + rows), chosen[at : at + rows]
            ]
            step += rows
        return out
