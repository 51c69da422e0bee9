"""The README's `python -m backend` examples run as written (in a scratch folder)."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def readme_commands() -> list[list[str]]:
    """Indented command lines of the README that call `.venv/bin/python -m backend`."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    text = re.sub(r"\\\n\s*", " ", text)  # join continued lines
    commands = []
    for line in text.splitlines():
        stripped = line.strip()
        if line.startswith("    ") and stripped.startswith(".venv/bin/python -m backend "):
            argv = shlex.split(stripped)
            commands.append([sys.executable, *argv[1:]])
    return commands


def test_the_readme_shows_a_record_and_slam_example() -> None:
    subcommands = [argv[3] for argv in readme_commands()]
    assert "record" in subcommands and "slam" in subcommands


def test_readme_examples_run(tmp_path: Path) -> None:
    (tmp_path / "sim_worlds").symlink_to(REPO / "sim_worlds")
    for argv in readme_commands():
        result = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, check=False)
        assert result.returncode == 0, f"{shlex.join(argv)} failed:\n{result.stderr}"
    assert (tmp_path / "run.jsonl").is_file()
    assert (tmp_path / "run-map" / "map.pgm").is_file()
    assert (tmp_path / "explore-map" / "map.pgm").is_file()  # the explore example's map
