"""The exploration benchmark's quick run: explore finishes the arena, and the report says so."""

from backend.bench import exploration


def test_the_quick_run_reports_a_finished_exploration_of_the_arena() -> None:
    report = exploration.run(quick=True)
    (row,) = [line for line in report.splitlines() if line.startswith("| arena |")]
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[2] == "1/1"  # explore finished by itself
    assert float(cells[3].split(" %")[0]) >= 95.0  # coverage of the final map
    assert "scans/s over the first tenth" in report


def test_coverage_after_takes_the_last_sample_at_or_before_the_count() -> None:
    run = exploration.ExplorationRun(
        scans=30,
        finished=True,
        coverage=0.9,
        scans_to_goal=None,
        coverage_at={10: 0.2, 20: 0.5, 30: 0.9},
        ate_m=0.0,
        precision=1.0,
        bumps=0,
        first_tenth_scans_per_s=1.0,
        last_tenth_scans_per_s=1.0,
    )
    assert exploration.coverage_after(run, 25) == 0.5
    assert exploration.coverage_after(run, 30) == 0.9
    assert exploration.coverage_after(run, 5) != exploration.coverage_after(run, 5)  # NaN
