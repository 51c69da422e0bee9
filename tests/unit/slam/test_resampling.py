"""Systematic resampling and the effective sample size."""

from __future__ import annotations

import numpy as np
import pytest

from backend.slam.resampling import (
    effective_sample_size,
    normalise_log_weights,
    systematic_resample,
)


def test_uniform_weights_keep_every_particle_once() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert systematic_resample(np.full(50, 1 / 50), rng).tolist() == list(range(50))


def test_copies_are_within_one_of_n_times_weight() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(2, 200))
        w = rng.exponential(size=n) ** 3
        w /= w.sum()
        chosen = systematic_resample(w, rng)
        assert len(chosen) == n and (np.diff(chosen) >= 0).all()
        counts = np.bincount(chosen, minlength=n)
        assert (np.abs(counts - n * w) < 1 + 1e-9).all()


def test_heavy_particles_are_picked_in_proportion() -> None:
    w = np.array([0.5, 0.25, 0.125, 0.125])
    counts = np.bincount(
        systematic_resample(np.repeat(w / 100, 100), np.random.default_rng(2)), minlength=400
    )
    per_group = counts.reshape(4, 100).sum(axis=1)
    assert per_group.tolist() == [200, 100, 50, 50]


def test_effective_sample_size() -> None:
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10)
    assert effective_sample_size(np.array([1.0, 0.0, 0.0])) == pytest.approx(1)
    assert effective_sample_size(np.array([0.5, 0.5, 0.0, 0.0])) == pytest.approx(2)


def test_normalise_log_weights_survives_huge_magnitudes() -> None:
    w = normalise_log_weights(np.array([-1e6, -1e6 + np.log(3.0)]))
    np.testing.assert_allclose(w, [0.25, 0.75])
