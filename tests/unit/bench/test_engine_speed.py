"""The engine speed section for BENCHMARKS.md: its table's shape, never its speeds."""

from __future__ import annotations

from pathlib import Path

import pytest

from backend.bench import engine_speed


def rows(section: str) -> list[list[str]]:
    """The table's body rows, as cells."""
    table = [line for line in section.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in table[2:]]


def test_the_section_has_a_row_per_particle_count_beside_the_previous_release() -> None:
    section = engine_speed.run(quick=True, particles=(4, 8), scans=12)
    assert section.startswith("## SLAM engine speed")
    body = rows(section)
    assert [row[0] for row in body] == ["4", "8"]
    for row in body:
        assert len(row) == 8
        assert float(row[1].replace(",", "")) > 0 and float(row[2].replace(",", "")) > 0
        if row[3] != "-":  # the previous release was measured (git and its commit are here)
            assert row[5].endswith("x")
        assert float(row[6]) >= 0  # the tiles of one viewer frame, in ms


def test_without_the_previous_release_its_figure_is_quoted(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_tree(folder: Path) -> None:
        return None

    monkeypatch.setattr(engine_speed, "previous_release_tree", no_tree)
    section = engine_speed.run(quick=True, particles=(4,), scans=8)
    ((particles, *cells),) = rows(section)
    assert particles == "4" and cells[2] == "-" and cells[4] == "-"
    assert engine_speed.PREVIOUS_QUOTED in section
