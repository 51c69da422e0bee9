"""The offline runner end to end: a small JSON Lines log in, every output file out."""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from backend.cli import slam as slam_cli
from backend.export.map_files import FILE_NAMES
from backend.logs.base import LogHeader
from backend.logs.jsonl import LogWriter
from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose
from tests.support.box_scans import box_ranges

SENSOR = SensorGeometry("ir", TURRET_ANGLES_RAD, max_range_m=0.7, noise_sd_m=0.01)


def write_log(path: Path, steps: int = 25) -> list[float]:
    times = []
    pose = Pose(-0.2, 0.0, 0.0)
    with path.open("w", encoding="utf-8") as stream:
        writer = LogWriter(stream, LogHeader(sensor=SENSOR, meta={"source": "test"}))
        for k in range(steps):
            t = 100.0 + 0.25 * k + 1e-7
            times.append(t)
            ranges = box_ranges(SENSOR, pose, 0.45, 0.35)
            writer.write(Observation(t=t, odom=pose, ranges_m=ranges, truth=pose))
            pose = compose(pose, Pose(0.02, 0.0, 0.05))
    return times


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    slam_cli.add_arguments(parser)
    return slam_cli.run(parser.parse_args(argv))


def test_runner_writes_every_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "run.jsonl"
    times = write_log(log)
    out = tmp_path / "out"
    assert run_cli([str(log), "--out", str(out), "--particles", "12", "--seed", "3"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([*FILE_NAMES, "stats.json"])
    stats = json.loads((out / "stats.json").read_text())
    assert stats["scans"] == 25 and stats["particles"] == 12 and stats["seed"] == 3
    assert (
        stats["scans_per_second"] > 0 and stats["peak_memory_mb"] > 0 and stats["wall_seconds"] > 0
    )
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert list(rows[0]) == ["t", "x", "y", "theta"]
    logged = [json.loads(line)["t"] for line in log.read_text().splitlines()[1:]]
    assert len(logged) == len(times)
    assert [float(r["t"]) for r in rows] == logged  # t unchanged from the log
    assert float(rows[0]["x"]) == 0.0 and float(rows[0]["y"]) == 0.0  # map frame = first pose
    meta = yaml.safe_load((out / "map.yaml").read_text())
    assert meta["image"] == "map.pgm" and meta["resolution"] == 0.01 and meta["mode"] == "trinary"
    matrix = np.load(out / "map.npy")
    assert (matrix == 100).sum() > 20 and (matrix == 0).sum() > 1000
    # The box wall ahead (x = 0.45 in the world, 0.65 in the map frame) is mapped occupied.
    ox, oy = meta["origin"][:2]
    rows_n = matrix.shape[0]
    col = int((0.65 - ox) / 0.01)
    row = rows_n - 1 - int((0.0 - oy) / 0.01)
    assert (matrix[row - 3 : row + 4, col - 3 : col + 4] == 100).any()
    assert "25 scans" in capsys.readouterr().err


def test_single_mode_and_resolution(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    write_log(log, steps=8)
    out = tmp_path / "single"
    argv = [
        str(log),
        "--out",
        str(out),
        "--particles",
        "5",
        "--mode",
        "single",
        "--resolution",
        "0.02",
    ]
    assert run_cli(argv) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["mode"] == "single" and stats["resolution_m"] == 0.02
    assert yaml.safe_load((out / "map.yaml").read_text())["resolution"] == 0.02


def test_update_thresholds_filter_fewer_scans_but_every_scan_gets_a_pose(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    write_log(log, steps=12)  # 2 cm and 0.05 rad per step
    out = tmp_path / "gmapping"
    argv = [str(log), "--out", str(out), "--particles", "5"]
    assert run_cli([*argv, "--linear-update", "0.05", "--angular-update", "1.0"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["scans"] == 12 and 2 <= stats["filtered_scans"] <= 5
    with (out / "trajectory.csv").open() as stream:
        assert len(list(csv.DictReader(stream))) == 12
    assert run_cli([*argv, "--linear-update", "0.05"]) == 0  # no turn threshold: same
    assert json.loads((out / "stats.json").read_text())["filtered_scans"] == stats["filtered_scans"]
    assert run_cli(argv) == 0
    assert json.loads((out / "stats.json").read_text())["filtered_scans"] == 12


def test_malformed_line_gives_its_number_and_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "bad.jsonl"
    write_log(log, steps=5)
    with log.open("a", encoding="utf-8") as stream:
        stream.write('{"type": "step", "t": 9.0, "odom": [0, 0], "scan": []}\n')
    assert run_cli([str(log), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "line 7" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "stats.json").exists()


def test_missing_log_and_bad_particles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli([str(tmp_path / "nope.jsonl"), "--out", str(tmp_path / "o")]) == 2
    assert "not found" in capsys.readouterr().err
    log = tmp_path / "run.jsonl"
    write_log(log, steps=2)
    assert run_cli([str(log), "--out", str(tmp_path / "o"), "--particles", "0"]) == 2


def test_runner_on_a_slice_of_the_intel_log(tmp_path: Path, intel_log: Path) -> None:
    out = tmp_path / "intel"
    argv = [str(intel_log), "--out", str(out), "--particles", "5", "--max-scans", "25"]
    assert run_cli(argv) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["scans"] == 25 and stats["beams"] == 180 and stats["resolution_m"] == 0.05
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert len(rows) == 25 and float(rows[0]["t"]) == pytest.approx(32.9068)


def test_loop_closure_flag(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    write_log(log, steps=40)
    out = tmp_path / "closed"
    assert run_cli([str(log), "--out", str(out), "--particles", "10", "--loop-closure"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["loop_closure"] is True and isinstance(stats["loops_closed"], int)
    assert stats["map_seconds"] >= 0
    with (out / "trajectory.csv").open() as stream:
        assert len(list(csv.DictReader(stream))) == 40
    assert run_cli([str(log), "--out", str(out), "--particles", "10"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["loop_closure"] is False and stats["loops_closed"] == 0


def test_walls_flag_switches_the_right_angle_prior(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    write_log(log, steps=20)
    out = tmp_path / "map"
    assert run_cli([str(log), "--out", str(out), "--particles", "10"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["rectilinear_walls"] is True  # the IR default
    assert 0.0 <= stats["right_angle_confidence"] <= 1.0
    assert run_cli([str(log), "--out", str(out), "--particles", "10", "--walls", "any"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["rectilinear_walls"] is False and stats["right_angle_confidence"] is None


def test_a_log_with_its_start_pose_is_mapped_in_the_world_frame(tmp_path: Path) -> None:
    """The header's start places the first pose; a log without it starts at the origin."""
    start = Pose(1.5, 0.75, math.pi / 2)
    log = tmp_path / "run.jsonl"
    write_log(log)
    lines = log.read_text().splitlines()
    header = json.loads(lines[0])
    placed = tmp_path / "placed.jsonl"
    placed.write_text("\n".join([json.dumps({**header, "start": list(start)}), *lines[1:]]) + "\n")
    for path, first in ((log, Pose(0.0, 0.0, 0.0)), (placed, start)):
        out = tmp_path / f"out-{path.stem}"
        assert run_cli([str(path), "--out", str(out), "--particles", "8", "--seed", "1"]) == 0
        rows = list(csv.reader((out / "trajectory.csv").open()))
        np.testing.assert_allclose([float(v) for v in rows[1][1:]], list(first), atol=1e-12)
        assert json.loads((out / "stats.json").read_text())["start_pose"] == list(first)
    plain = np.load(tmp_path / "out-run" / "map.npy")
    turned = np.load(tmp_path / "out-placed" / "map.npy")
    assert (plain == 100).sum() == pytest.approx((turned == 100).sum(), rel=0.2)
    origin = yaml.safe_load((tmp_path / "out-placed" / "map.yaml").read_text())["origin"]
    assert origin[0] < start.x and origin[1] < start.y  # the map lies around the start
