from pathlib import Path

from backend.cli import main


def test_quick_simulator_benchmark_writes_a_markdown_report(tmp_path: Path) -> None:
    out = tmp_path / "BENCHMARKS.md"
    assert main(["bench", "--only", "sim", "--quick", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# Benchmarks")
    assert "cores" in text and "numpy" in text
    assert "## Simulator" in text
    assert "IR turret" in text and "lidar" in text


def test_update_replaces_only_the_suites_sections(tmp_path: Path) -> None:
    out = tmp_path / "BENCHMARKS.md"
    out.write_text(
        "# Benchmarks\n\nWritten by `make bench` on 2026-01-01.\n\n"
        "## Simulator\n\nold simulator figures\n\n## Dashboard\n\nold dashboard figures\n"
    )
    assert main(["bench", "--only", "sim", "--quick", "--update", "--out", str(out)]) == 0
    text = out.read_text()
    assert "old simulator figures" not in text and "IR turret" in text
    assert "## Dashboard\n\nold dashboard figures\n" in text  # kept as it was
    assert text.index("## Simulator") < text.index("## Dashboard")  # and in its place
    assert "Written by `make bench` on 2026-01-01." in text and "--update --only sim" in text
