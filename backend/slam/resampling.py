"""Resampling (Probabilistic Robotics, ch. 4.3): systematic, and only when the weights degenerate.

Systematic (low-variance) resampling draws one random offset and N evenly
spaced pointers into the cumulative weights: a particle of weight w is copied
floor(N·w) or ceil(N·w) times, never more, never less, so good hypotheses are
not lost by chance. It is the student project's numpy ``searchsorted`` form.

Resampling itself throws information away, so it is done only when the
effective sample size 1 / Σw² falls below a threshold (half the particles by
default; Doucet, and GMapping).
"""

from __future__ import annotations

import numpy as np


def normalise_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Weights summing to one from unnormalised log weights, without overflow."""
    shifted = np.exp(log_weights - np.max(log_weights))
    return shifted / shifted.sum()


def effective_sample_size(weights: np.ndarray) -> float:
    """1 / Σ w² of normalised weights: N for uniform weights, 1 when one particle has it all."""
    return float(1.0 / np.sum(np.square(weights)))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices of the particles to keep (length N, sorted), drawn systematically."""
    n = len(weights)
    pointers = (rng.random() + np.arange(n)) / n
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # guard against rounding: every pointer must land on a particle
    return np.searchsorted(cumulative, pointers, side="right")
