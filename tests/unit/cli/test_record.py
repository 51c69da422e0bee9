import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from backend.cli import main
from backend.logs.jsonl import read_jsonl_log
from backend.sim.world import BUNDLED_WORLDS_DIR, load_world

LABYRINTH = BUNDLED_WORLDS_DIR / "labyrinth.yaml"


def record(tmp_path: Path, name: str, *extra: str) -> Path:
    out = tmp_path / name
    argv = ["record", "--world", str(LABYRINTH), "--out", str(out), *extra]
    assert main(argv) == 0
    return out


def test_writes_the_log_format_of_the_design(tmp_path: Path) -> None:
    out = record(tmp_path, "run.jsonl", "--policy", "wall-follow", "--steps", "25", "--seed", "5")
    lines = out.read_text().splitlines()
    header = json.loads(lines[0])
    assert (
        header["type"] == "header" and header["format"] == "ev3slam-log" and header["version"] == 1
    )
    assert len(header["sensor"]["beam_angles"]) == 36
    assert header["sensor"]["max_range"] == pytest.approx(0.7)
    assert header["robot"]["wheel_diameter"] == pytest.approx(0.056)
    assert header["world"] == "labyrinth" and header["seed"] == 5
    assert header["start"] == list(load_world(LABYRINTH).start)  # SLAM maps in the world frame
    steps = [json.loads(line) for line in lines[1:]]
    assert len(steps) == 25
    assert all(s["type"] == "step" and len(s["scan"]) == 36 for s in steps)
    assert steps[0]["odom"] == [0.0, 0.0, 0.0]
    assert any(r is None for s in steps for r in s["scan"])  # the IR sees nothing beyond 70 cm
    times = [s["t"] for s in steps]
    assert times == sorted(times) and times[-1] > times[0]
    # The robot moved, and the reader reads back what was written.
    log = read_jsonl_log(out)
    observations = list(log.steps)
    assert len(observations) == 25
    first, last = observations[0].truth, observations[-1].truth
    assert first is not None and last is not None
    assert np.hypot(last.x - first.x, last.y - first.y) > 0.2


def test_same_seed_same_log_and_another_seed_another(tmp_path: Path) -> None:
    a = record(tmp_path, "a.jsonl", "--steps", "15", "--seed", "7")
    b = record(tmp_path, "b.jsonl", "--steps", "15", "--seed", "7")
    c = record(tmp_path, "c.jsonl", "--steps", "15", "--seed", "8")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_teleop_plays_the_keys_and_stops_when_they_run_out(tmp_path: Path) -> None:
    out = record(tmp_path, "keys.jsonl", "--policy", "teleop", "--keys", "wwwaa", "--steps", "50")
    steps = list(read_jsonl_log(out).steps)
    assert len(steps) == 6  # one scan before each of the five keys, and one after the last
    assert steps[3].odom.x == pytest.approx(0.15, abs=0.01)
    assert steps[5].odom.theta == pytest.approx(np.radians(30), abs=0.02)


def test_other_sensors_by_name(tmp_path: Path) -> None:
    out = record(tmp_path, "lidar.jsonl", "--sensor", "lidar", "--steps", "3")
    log = read_jsonl_log(out)
    assert log.header.sensor.beam_count == 360
    assert log.header.sensor.max_range_m == pytest.approx(8.0)


def test_a_bad_world_is_an_error_not_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: missing.png\nresolution: 0.01\norigin: [0, 0, 0]\n")
    code = main(["record", "--world", str(bad), "--out", str(tmp_path / "x.jsonl")])
    assert code == 2
    assert "cannot load the world" in capsys.readouterr().err
    assert not (tmp_path / "x.jsonl").exists()


def test_runs_as_a_module_from_the_shell(tmp_path: Path) -> None:
    out = tmp_path / "shell.jsonl"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "backend",
            "record",
            "--world",
            str(LABYRINTH),
            "--steps",
            "3",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "wrote 3 steps" in result.stderr
    assert len(out.read_text().splitlines()) == 4


def test_explore_finishes_by_itself_and_writes_a_log_slam_maps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "explore.jsonl"
    arena = BUNDLED_WORLDS_DIR / "arena.yaml"
    argv = ["record", "--world", str(arena), "--policy", "explore", "--steps", "300"]
    assert main([*argv, "--particles", "30", "--out", str(out)]) == 0
    assert "the policy was done" in capsys.readouterr().err
    log = read_jsonl_log(out)
    assert log.header.meta["policy"] == "explore"
    scans = len(list(log.steps))
    assert 0 < scans < 300  # no reachable frontier left, long before the step limit

    assert main(["slam", str(out), "--out", str(tmp_path / "map")]) == 0
    stats = json.loads((tmp_path / "map" / "stats.json").read_text())
    assert stats["scans"] == scans
    assert (tmp_path / "map" / "map.pgm").is_file()


def test_particles_must_be_positive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["record", "--world", str(LABYRINTH), "--policy", "explore", "--particles", "0"]
    assert main([*argv, "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "--particles" in capsys.readouterr().err
