"""Our JSON Lines log: write→read round trip, null ranges, optional truth, and malformed lines
reported with their line numbers."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from backend.logs.base import LogFormatError, LogHeader
from backend.logs.jsonl import LogWriter, header_line, read_jsonl_log, step_line
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose

SENSOR = SensorGeometry(
    kind="ir",
    beam_angles_rad=(0.0, math.pi / 2, math.pi),
    max_range_m=0.7,
    min_range_m=0.02,
    noise_sd_m=0.01,
    offset_m=(0.05, 0.0),
)
HEADER = LogHeader(sensor=SENSOR, robot=RobotGeometry(), meta={"world": "maze1", "seed": 3})


def write_log(path: Path, header: LogHeader, steps: list[Observation]) -> None:
    with path.open("w") as stream:
        writer = LogWriter(stream, header)
        for step in steps:
            writer.write(step)


def step(t: float, truth: Pose | None = None, ranges: list[float] | None = None) -> Observation:
    values = [0.25, math.nan, 0.5] if ranges is None else ranges
    return Observation(t=t, odom=Pose(t, -t, 0.1 * t), ranges_m=np.array(values), truth=truth)


def test_round_trip_keeps_header_and_steps(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    written = [step(0.0, truth=Pose(0.0, 0.0, 0.0)), step(0.5), step(1.25, truth=Pose(1, 2, 3))]
    write_log(path, HEADER, written)
    log = read_jsonl_log(path)
    assert log.header == HEADER
    read = list(log.steps)
    assert len(read) == 3
    for a, b in zip(written, read, strict=True):
        assert b.t == a.t
        assert b.odom == pytest.approx(a.odom)
        np.testing.assert_array_equal(b.ranges_m, a.ranges_m)  # NaN == NaN here
        assert b.ranges_m.dtype == np.float64
        assert (b.truth is None) == (a.truth is None)
    assert read[2].truth == pytest.approx(Pose(1, 2, 3))


def test_the_start_pose_in_the_header_round_trips(tmp_path: Path) -> None:
    """A simulator log says where in the world it starts; other logs say nothing."""
    path = tmp_path / "run.jsonl"
    start = Pose(0.255, 0.255, 1.5707959999999996)
    header = LogHeader(sensor=SENSOR, meta={"source": "sim", "start": list(start)})
    write_log(path, header, [step(0.0)])
    assert json.loads(path.read_text().splitlines()[0])["start"] == list(start)
    assert read_jsonl_log(path).header.start_pose == start  # exactly: floats in full
    write_log(path, HEADER, [step(0.0)])
    assert read_jsonl_log(path).header.start_pose is None


def test_no_return_is_written_as_null_and_read_back_as_nan() -> None:
    record = json.loads(step_line(step(0.0, ranges=[0.25, math.nan, math.inf])))
    assert record["scan"] == [0.25, None, None]
    assert "truth" not in record


def test_header_without_robot_reads_back_as_none(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    write_log(path, LogHeader(sensor=SENSOR), [step(0.0)])
    assert read_jsonl_log(path).header.robot is None


def test_metadata_cannot_overwrite_the_reserved_header_fields() -> None:
    header = LogHeader(sensor=SENSOR, meta={"format": "other", "version": 9, "note": "x"})
    record = json.loads(header_line(header))
    assert (record["format"], record["version"], record["note"]) == ("ev3slam-log", 1, "x")


def test_writer_refuses_a_scan_of_the_wrong_length() -> None:
    writer = LogWriter(io.StringIO(), HEADER)
    with pytest.raises(ValueError, match="3 beams"):
        writer.write(step(0.0, ranges=[0.1, 0.2]))


GOOD_HEADER = header_line(HEADER)


def good_step(t: float) -> str:
    return step_line(step(t))


DROP = object()  # a field value meaning "leave the field out"


def with_field(at: float, **fields: object) -> str:
    """A good step line at time ``at`` with some fields replaced (or dropped)."""
    record = json.loads(good_step(at))
    record.update(fields)
    return json.dumps({k: v for k, v in record.items() if v is not DROP})


@pytest.mark.parametrize(
    ("lines", "bad_line", "problem"),
    [
        ([GOOD_HEADER, good_step(0.0), '{"type": "step", "t": 1.0,'], 3, "not valid JSON"),
        ([good_step(0.0), good_step(1.0)], 1, "expected a header"),
        ([GOOD_HEADER.replace("ev3slam-log", "other-log")], 1, "is this an ev3slam log"),
        ([GOOD_HEADER.replace('"version": 1', '"version": 2')], 1, "version 2 is not supported"),
        ([GOOD_HEADER.replace('"version": 1', '"version": true')], 1, "is not supported"),
        ([GOOD_HEADER, good_step(0.0), with_field(1.0, scan=[0.1, 0.2])], 3, "has 2 ranges"),
        ([GOOD_HEADER, with_field(0.0, scan=[0.1, -0.2, 0.3])], 2, "non-negative"),
        ([GOOD_HEADER, good_step(0.0), with_field(1.0, odom=DROP)], 3, '"odom" is missing'),
        ([GOOD_HEADER, with_field(0.0, odom=[1, 2])], 2, '"odom" must be [x, y, theta]'),
        ([GOOD_HEADER, with_field(0.0, truth=[1, "a", 2])], 2, '"truth" must be'),
        ([GOOD_HEADER, with_field(0.0, t="soon")], 2, '"t" must be a number'),
        (
            [GOOD_HEADER, good_step(0.0), "", good_step(2.0), good_step(1.0)],
            5,
            "time goes backwards",
        ),
        ([GOOD_HEADER, "[1, 2, 3]"], 2, "expected a JSON object"),
        ([GOOD_HEADER, '{"type": "note"}'], 2, 'expected "type": "step"'),
        ([GOOD_HEADER.replace('"sensor"', '"sensors"')], 1, "missing the field 'sensor'"),
        ([GOOD_HEADER.replace('"sensor"', '"start": [1, 2], "sensor"')], 1, '"start" must be'),
    ],
)
def test_malformed_lines_name_their_line_number(
    tmp_path: Path, lines: list[str], bad_line: int, problem: str
) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError) as caught:
        list(read_jsonl_log(path).steps)
    assert caught.value.line_number == bad_line
    assert problem in caught.value.problem
    assert f"line {bad_line}:" in str(caught.value)


def test_an_empty_file_is_rejected_at_line_one(tmp_path: Path) -> None:
    path = tmp_path / "empty.jsonl"
    path.write_text("\n\n")
    with pytest.raises(LogFormatError) as caught:
        read_jsonl_log(path)
    assert caught.value.line_number == 1
    assert "empty" in caught.value.problem


def test_header_errors_surface_when_the_log_is_opened(tmp_path: Path) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text(GOOD_HEADER.replace('"version": 1', '"version": 7') + "\n")
    with pytest.raises(LogFormatError):
        read_jsonl_log(path)  # not only when the steps are read


def test_a_last_line_cut_off_by_a_crash_ends_the_log(tmp_path: Path) -> None:
    path = tmp_path / "crashed.jsonl"
    header = LogHeader(sensor=SENSOR)
    with path.open("w") as stream:
        writer = LogWriter(stream, header)
        for i in range(3):
            writer.write(
                Observation(
                    t=float(i), odom=Pose(0.1 * i, 0, 0), ranges_m=np.full(SENSOR.beam_count, 0.5)
                )
            )
        stream.write('{"type": "step", "t": 3.0, "odom": [0.3, 0')  # the process died here
    steps = list(read_jsonl_log(path).steps)
    assert [s.t for s in steps] == [0.0, 1.0, 2.0]


def test_a_malformed_line_in_the_middle_is_still_an_error(tmp_path: Path) -> None:
    path = tmp_path / "broken.jsonl"
    with path.open("w") as stream:
        writer = LogWriter(stream, LogHeader(sensor=SENSOR))
        writer.write(
            Observation(t=0.0, odom=Pose(0, 0, 0), ranges_m=np.full(SENSOR.beam_count, 0.5))
        )
        stream.write('{"type": "step", "t": 1.0, "odom": [0.3, 0\n')
        writer.write(
            Observation(t=2.0, odom=Pose(0, 0, 0), ranges_m=np.full(SENSOR.beam_count, 0.5))
        )
    with pytest.raises(LogFormatError) as caught:
        list(read_jsonl_log(path).steps)
    assert caught.value.line_number == 3
