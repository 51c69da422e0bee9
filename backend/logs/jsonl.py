"""Our own log format: JSON Lines, a header line then one line per step (docs/formats.md).

    {"type": "header", "format": "ev3slam-log", "version": 1, "start": [x, y, theta],
     "sensor": {...}, "robot": {...}}
    {"type": "step", "t": 0.0, "odom": [x, y, theta], "scan": [r0, null, ...], "truth": [x, y, theta]}

Ranges are metres; ``null`` is a beam that saw nothing within range. ``truth``
and the header's ``start`` (the first pose in the world) appear only in logs
recorded in the simulator. A malformed line is an error naming its line number,
except a last line cut off by a crash (no newline, not JSON), which ends the
log: the steps before it are all complete.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from backend.logs.base import START_KEY, LogFormatError, LogHeader, RecordedLog
from backend.logs.text_lines import check_position, numbered_lines
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose

LOG_FORMAT = "ev3slam-log"
LOG_VERSION = 1
_RESERVED_HEADER_KEYS = frozenset({"type", "format", "version", "sensor", "robot"})


def header_line(header: LogHeader) -> str:
    """The first line of a log, without its newline."""
    # Metadata first, and without the reserved keys, so it can never overwrite them.
    meta = {k: v for k, v in header.meta.items() if k not in _RESERVED_HEADER_KEYS}
    record: dict[str, Any] = {
        "type": "header",
        "format": LOG_FORMAT,
        "version": LOG_VERSION,
        **meta,
        "sensor": header.sensor.to_header(),
    }
    if header.robot is not None:
        record["robot"] = header.robot.to_header()
    return json.dumps(record)


def step_line(observation: Observation) -> str:
    """One step of a log, without its newline; NaN (and infinite) ranges become ``null``.

    Numbers are written in full (JSON's shortest round-trip form), so that replaying a log
    repeats the run exactly: a micrometre of rounding can move a ray across a cell edge."""
    scan = [float(r) if math.isfinite(r) else None for r in observation.ranges_m]
    record: dict[str, Any] = {
        "type": "step",
        "t": float(observation.t),
        "odom": [float(v) for v in observation.odom],
        "scan": scan,
    }
    if observation.truth is not None:
        record["truth"] = [float(v) for v in observation.truth]
    return json.dumps(record)


class LogWriter:
    """Writes a log line by line and flushes each line, so a crash loses at most one step."""

    def __init__(self, stream: IO[str], header: LogHeader) -> None:
        self._stream = stream
        self._beam_count = header.sensor.beam_count
        self._write(header_line(header))

    def write(self, observation: Observation) -> None:
        if len(observation.ranges_m) != self._beam_count:
            raise ValueError(
                f"scan has {len(observation.ranges_m)} ranges; the header declares "
                f"{self._beam_count} beams"
            )
        self._write(step_line(observation))

    def _write(self, line: str) -> None:
        self._stream.write(line + "\n")
        self._stream.flush()


def read_jsonl_log(path: str | Path) -> RecordedLog:
    """Open one of our logs; raises LogFormatError (with the line number) on a malformed line."""
    path = Path(path)
    lines = _numbered_lines(path)
    try:
        line_number, first = next(lines)
    except StopIteration:
        raise LogFormatError(path, 1, "the file is empty; expected a header line") from None
    header = parse_header(path, line_number, first)
    return RecordedLog(header, _steps(path, lines, header.sensor.beam_count))


def _numbered_lines(path: Path) -> Iterator[tuple[int, str]]:
    with path.open("r", encoding="utf-8", errors="replace") as stream:
        for line_number, line in numbered_lines(stream, path):
            if line.strip():
                yield line_number, line


def parse_header(path: str | Path, line_number: int, line: str) -> LogHeader:
    """Parse and check the header line."""
    record = _json_object(path, line_number, line)
    if record.get("type") != "header" or record.get("format") != LOG_FORMAT:
        raise LogFormatError(
            path,
            line_number,
            f'expected a header {{"type": "header", "format": "{LOG_FORMAT}", ...}} '
            "as the first line; is this an ev3slam log?",
        )
    version = record.get("version")
    if not (type(version) is int and version == LOG_VERSION):  # true == 1 in Python
        raise LogFormatError(
            path,
            line_number,
            f"log version {record.get('version')!r} is not supported (this reader reads "
            f"version {LOG_VERSION})",
        )
    try:
        sensor = SensorGeometry.from_header(record["sensor"])
        robot = RobotGeometry.from_header(record["robot"]) if "robot" in record else None
    except KeyError as error:
        raise LogFormatError(path, line_number, f"header is missing the field {error}") from None
    except (TypeError, ValueError, IndexError) as error:
        raise LogFormatError(
            path, line_number, f"header has a bad sensor or robot: {error}"
        ) from None
    _pose(path, line_number, record, START_KEY)  # a malformed start is refused here
    meta = {k: v for k, v in record.items() if k not in _RESERVED_HEADER_KEYS}
    return LogHeader(sensor=sensor, robot=robot, meta=meta)


def _steps(path: Path, lines: Iterator[tuple[int, str]], beam_count: int) -> Iterator[Observation]:
    previous_t = -math.inf
    for line_number, line in lines:
        if _cut_off_by_a_crash(line):
            return  # the writer died mid-line: everything before it is a complete log
        observation = parse_step(path, line_number, line, beam_count)
        if observation.t < previous_t:
            raise LogFormatError(
                path, line_number, f"time goes backwards ({observation.t} after {previous_t})"
            )
        previous_t = observation.t
        yield observation


def _cut_off_by_a_crash(line: str) -> bool:
    """True for a last line without its newline that is not JSON: a write cut short by a crash.

    The writer flushes whole lines, so only the very last line of a log can be
    cut short; treating it as the end keeps every complete step of the run.
    """
    if line.endswith("\n"):
        return False
    try:
        json.loads(line)
    except json.JSONDecodeError:
        return True
    return False


def parse_step(path: str | Path, line_number: int, line: str, beam_count: int) -> Observation:
    """Parse one step line; every problem is reported with its line number."""
    record = _json_object(path, line_number, line)
    if record.get("type") != "step":
        raise LogFormatError(
            path, line_number, f'expected "type": "step", got {record.get("type")!r}'
        )
    t = record.get("t")
    if not _is_number(t):
        raise LogFormatError(path, line_number, '"t" must be a number (seconds)')
    odom = _pose(path, line_number, record, "odom")
    if odom is None:
        raise LogFormatError(path, line_number, '"odom" is missing; expected [x, y, theta]')
    scan = record.get("scan")
    if not isinstance(scan, list):
        raise LogFormatError(path, line_number, '"scan" must be a list of ranges (metres or null)')
    if len(scan) != beam_count:
        raise LogFormatError(
            path,
            line_number,
            f'"scan" has {len(scan)} ranges; the header declares {beam_count} beams',
        )
    if not all(r is None or (_is_number(r) and r >= 0) for r in scan):
        raise LogFormatError(
            path, line_number, '"scan" ranges must be non-negative numbers or null'
        )
    ranges = np.array([math.nan if r is None else float(r) for r in scan], dtype=np.float64)
    truth = _pose(path, line_number, record, "truth")
    return Observation(t=float(t), odom=odom, ranges_m=ranges, truth=truth)  # type: ignore[arg-type]


def _json_object(path: str | Path, line_number: int, line: str) -> dict[str, Any]:
    try:
        record = json.loads(line)
    except json.JSONDecodeError as error:
        raise LogFormatError(path, line_number, f"not valid JSON ({error.msg})") from None
    if not isinstance(record, dict):
        raise LogFormatError(path, line_number, "expected a JSON object")
    return record


def _pose(path: str | Path, line_number: int, record: dict[str, Any], key: str) -> Pose | None:
    value = record.get(key)
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value)):
        raise LogFormatError(path, line_number, f'"{key}" must be [x, y, theta] numbers')
    check_position(path, line_number, f'"{key}" x y', float(value[0]), float(value[1]))
    return Pose(float(value[0]), float(value[1]), float(value[2]))


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
