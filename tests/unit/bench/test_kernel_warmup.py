"""The kernels' warm-up figures for BENCHMARKS.md."""

from __future__ import annotations

import pytest

from backend.bench import kernel_warmup


def test_the_warm_up_paragraph_gives_both_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernel_warmup, "warm_up_seconds", lambda: (7.25, 0.31))
    (line,) = kernel_warmup.lines()
    assert "7.2 s" in line and "0.31 s" in line
