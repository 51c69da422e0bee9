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
