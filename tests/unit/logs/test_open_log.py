"""open_log: the format is recognised from the content, whatever the file is called."""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import numpy as np
import pytest

from backend.logs.base import LogFormatError, LogHeader
from backend.logs.jsonl import LogWriter
from backend.logs.open_log import open_log, sniff_log_format
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose

CARMEN_TEXT = (
    "# CARMEN\nPARAM robot_frontlaser_offset 0.0 nohost 0\n"
    "ODOM 0 0 0 0 0 0 1.0 h 1.0\n"
    "FLASER 2 1.0 2.0 0 0 0 0 0 0 1.0 h 1.0\n"
)
BREEZY_TEXT = " ".join(["1000000", "0", "10", "20"] + ["0"] * 20 + ["1500"] * 682 + ["0"]) + "\n"


def jsonl_text() -> str:
    sensor = SensorGeometry(kind="ir", beam_angles_rad=(0.0, 1.0), max_range_m=0.7)
    stream = io.StringIO()
    writer = LogWriter(stream, LogHeader(sensor=sensor))
    writer.write(Observation(t=0.5, odom=Pose(0, 0, 0), ranges_m=np.array([0.3, np.nan])))
    return stream.getvalue()


def test_our_jsonl_is_recognised_under_any_name(tmp_path: Path) -> None:
    path = tmp_path / "run.log"  # a CARMEN-like name
    path.write_text("\n" + jsonl_text())
    log = open_log(path)
    assert log.header.sensor.kind == "ir"
    (step,) = list(log.steps)
    assert step.t == 0.5


def test_carmen_text_and_gzip_are_recognised_under_any_name(tmp_path: Path) -> None:
    text = tmp_path / "run.dat"  # a BreezySLAM-like name
    text.write_text(CARMEN_TEXT)
    packed = tmp_path / "run.jsonl"  # gzip behind a JSON Lines name
    packed.write_bytes(gzip.compress(CARMEN_TEXT.encode()))
    for path in (text, packed):
        log = open_log(path)
        assert log.header.meta["source"] == "carmen"
        assert len(list(log.steps)) == 1


def test_breezyslam_is_recognised_under_any_name(tmp_path: Path) -> None:
    path = tmp_path / "run.clf"
    path.write_text(BREEZY_TEXT)
    log = open_log(path)
    assert log.header.meta["source"] == "breezyslam"
    (scan,) = list(log.steps)
    assert scan.t == 1.0
    assert scan.ranges_m[100] == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("content", "kind"),
    [
        (jsonl_text(), "jsonl"),
        ('{"type": "step"}\n', "jsonl"),
        (CARMEN_TEXT, "carmen"),
        ("NEFF 15\n", "carmen"),
        (BREEZY_TEXT, "breezy"),
        ("1 2 3\n", "unknown"),
        ("hello world\n", "unknown"),
    ],
)
def test_sniffing(tmp_path: Path, content: str, kind: str) -> None:
    path = tmp_path / "log"
    path.write_text(content)
    assert sniff_log_format(path) == (kind, 1)


def test_an_unknown_format_names_the_supported_ones(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("\n\nthis is not a log\n")
    with pytest.raises(LogFormatError) as caught:
        open_log(path)
    assert caught.value.line_number == 3
    for name in ("JSON Lines", "CARMEN", "BreezySLAM"):
        assert name in caught.value.problem


def test_a_json_file_that_is_not_our_log_gets_the_jsonl_readers_explanation(
    tmp_path: Path,
) -> None:
    path = tmp_path / "other.json"
    path.write_text('{"type": "header", "format": "rosbag"}\n')
    with pytest.raises(LogFormatError, match="is this an ev3slam log"):
        open_log(path)


def test_an_empty_file_is_a_log_format_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.log"
    path.write_text("\n  \n")
    with pytest.raises(LogFormatError) as caught:
        open_log(path)
    assert caught.value.line_number == 1
    assert "empty" in caught.value.problem


def test_a_missing_file_names_its_path(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.log"
    with pytest.raises(FileNotFoundError, match=r"nowhere\.log"):
        open_log(path)


def test_a_directory_is_not_a_log(tmp_path: Path) -> None:
    with pytest.raises(IsADirectoryError):
        open_log(tmp_path)


def test_the_shared_datasets_open_with_their_readers(intel_log: Path, breezy_exp1: Path) -> None:
    assert open_log(intel_log).header.meta["source"] == "carmen"
    assert open_log(breezy_exp1).header.meta["source"] == "breezyslam"
