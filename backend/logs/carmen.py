"""CARMEN laser logs (``.log``, ``.clf``, optionally gzip-compressed): the public SLAM benchmarks.

Two message types are read, the others (``PARAM``, ``NEFF``, ``SYNC``, ``RLASER``,
``ROBOTLASER1``, ``#`` comments, ...) are skipped:

    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp

One Observation per FLASER line:

* ``t`` is the FLASER's ``ipc_timestamp``, unchanged (seconds).
* ``odom`` is the ODOM pose interpolated at that time (linear in x and y, along the
  shorter arc in theta) between the ODOM samples around it; before the first or
  after the last ODOM sample the nearest one is used. A log without ODOM lines
  uses the FLASER's own ``odom_x odom_y odom_theta``.
* ``ranges_m``: the n ranges in metres; a range at or beyond ``max_range_m`` (the
  lasers report "nothing" as ~81.83 m) or at or below zero is NaN (no return).
* ``truth`` stays None: the FLASER's ``x y theta`` is a pose estimated by
  someone's SLAM, a reference and not ground truth; read it with
  ``read_carmen_reference_poses``.

Beam angles: FLASER carries none. We use the CARMEN/GMapping reading of a front
laser, a 180 degree field of view starting at -90 degrees in steps of 180/n
degrees: ``angle_i = -pi/2 + i*pi/n``. For the usual n = 180 that is exactly
-90, -89, ..., +89 degrees (1 degree steps); ``linspace(-pi/2, pi/2, n)`` would
instead stretch the steps to 180/179 degrees, which no SICK LMS produces.

Re-anchored odometry ("corrected" logs). Some published logs, such as the Intel
Research Lab ``intel-corrected.log``, were written by a tool that, after every
FLASER, emits an ODOM line with timestamp 0 (earlier than the scan) carrying the
scan's corrected pose, and continues the ODOM stream from there. Read naively,
such a log's odometry would contain the reference trajectory's corrections. The
reader recognises such a marker (an ODOM line directly after a FLASER, equal to
its ``x y theta``, stamped before it) and chains the odometry across it, so the
odometry increments between consecutive scans are exactly the raw increments
the log contains and the reference corrections never leak into the odometry.
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections import deque
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from backend.logs.base import LogFormatError, LogHeader, RecordedLog
from backend.logs.text_lines import check_position, numbered_lines
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose, relative, wrap_angle

DEFAULT_MAX_RANGE_M = 50.0
"""Ranges at or beyond this are "no return": the SICK lasers of these logs report nothing as
~81.83 m, and the datasets README advises treating anything above ~50 m that way."""

FLASER_NOISE_SD_M = 0.03
"""Range noise of a SICK LMS 2xx front laser at indoor distances, as a likelihood model sees it."""

GZIP_MAGIC = b"\x1f\x8b"
ODOM_TOKEN_COUNT = 10  # ODOM + 9 fields
FLASER_TAIL_TOKEN_COUNT = (
    9  # x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
)
ODOM_WINDOW_SAMPLES = 512
MAX_PENDING_SCANS = 1000  # scans held while waiting for an ODOM sample at or after their time
"""ODOM samples kept for interpolation; a FLASER far older than that many ODOM lines gets the
nearest sample kept, which only matters for logs whose timestamps are badly out of order."""
MARKER_POSE_TOLERANCE = 1e-6


def carmen_beam_angles_rad(beam_count: int) -> tuple[float, ...]:
    """Beam angles in the robot frame of an n-beam FLASER: -pi/2 + i*pi/n (see module doc)."""
    return tuple(-0.5 * math.pi + i * math.pi / beam_count for i in range(beam_count))


def is_gzip(path: str | Path) -> bool:
    """True if the file starts with the gzip magic bytes, whatever its name."""
    with Path(path).open("rb") as stream:
        return stream.read(2) == GZIP_MAGIC


def open_text(path: str | Path) -> IO[str]:
    """Open a text log for reading, decompressing it on the fly if it is gzip-compressed."""
    path = Path(path)
    if is_gzip(path):
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return path.open("r", encoding="utf-8", errors="replace")


@dataclass(frozen=True)
class _Flaser:
    line_number: int
    ranges_m: np.ndarray  # raw, before the max-range rule
    pose: Pose  # x y theta: the logging program's (here: corrected) pose
    odom: Pose  # odom_x odom_y odom_theta
    t: float  # ipc_timestamp


@dataclass(frozen=True)
class _Odom:
    line_number: int
    pose: Pose
    t: float  # ipc_timestamp


def read_carmen_log(path: str | Path, max_range_m: float = DEFAULT_MAX_RANGE_M) -> RecordedLog:
    """Open a CARMEN log; steps stream lazily, a malformed line raises LogFormatError."""
    path = Path(path)
    if not max_range_m > 0:
        raise ValueError("max_range_m must be positive")
    survey = _survey(path)
    sensor = SensorGeometry(
        kind="carmen-flaser",
        beam_angles_rad=carmen_beam_angles_rad(survey.beam_count),
        max_range_m=max_range_m,
        noise_sd_m=FLASER_NOISE_SD_M,
    )
    meta = {
        "source": "carmen",
        "file": path.name,
        "beam_angles": "-pi/2 + i*pi/n (180 degree field of view from -90 degrees)",
        "odometry": (
            "ODOM interpolated at each FLASER ipc_timestamp"
            if survey.has_odom
            else "FLASER odom_x odom_y odom_theta (the log has no ODOM lines)"
        ),
        "odometry_reanchored": survey.reanchored,
        "time": "FLASER ipc_timestamp, seconds, unchanged",
    }
    header = LogHeader(sensor=sensor, robot=None, meta=meta)
    return RecordedLog(header, _steps(path, survey, max_range_m))


def read_carmen_reference_poses(path: str | Path) -> list[tuple[float, Pose]]:
    """The (ipc_timestamp, x y theta) of every FLASER line, in file order.

    In a "corrected" log this is the SLAM-corrected trajectory that benchmarks
    compare against (a reference, not ground truth); the Observation stays free
    of it so that nothing downstream can mistake it for the truth.
    """
    path = Path(path)
    beam_count: int | None = None
    poses: list[tuple[float, Pose]] = []
    for message in _messages(path):
        if isinstance(message, _Flaser):
            beam_count = _check_beam_count(path, message, beam_count)
            poses.append((message.t, message.pose))
    return poses


# -- reading ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Survey:
    beam_count: int
    has_odom: bool
    reanchored: bool


def _survey(path: Path) -> _Survey:
    """Read ahead as far as needed to build the header: the first FLASER's beam count,
    whether the log has ODOM lines at all and whether its odometry is re-anchored."""
    first: _Flaser | None = None
    has_odom = False
    last_line = 0
    messages = _messages(path)
    try:
        for message in messages:
            last_line = message.line_number
            if isinstance(message, _Odom):
                has_odom = True
                if first is not None:
                    return _Survey(len(first.ranges_m), True, _is_marker(message, first))
            elif first is None:
                first = message
    finally:
        messages.close()
    if first is None:
        raise LogFormatError(
            path,
            max(last_line, 1),
            "no FLASER line in this CARMEN log (only FLASER scans are read; RLASER and "
            "ROBOTLASER1 are skipped)",
        )
    return _Survey(len(first.ranges_m), has_odom, False)


def _messages(path: Path) -> Generator[_Flaser | _Odom, None, None]:
    """The ODOM and FLASER lines of the file, parsed, in file order."""
    line_number = 0
    with open_text(path) as stream:
        try:
            for line_number, line in numbered_lines(stream, path):
                tokens = line.split()
                if not tokens:
                    continue
                if tokens[0] == "ODOM":
                    yield _parse_odom(path, line_number, tokens)
                elif tokens[0] == "FLASER":
                    yield _parse_flaser(path, line_number, tokens)
        except (OSError, EOFError, zlib.error) as error:  # truncated or corrupt gzip stream
            raise LogFormatError(
                path, line_number + 1, f"cannot decompress the file here ({error})"
            ) from None


def _parse_odom(path: Path, line_number: int, tokens: list[str]) -> _Odom:
    if len(tokens) != ODOM_TOKEN_COUNT:
        raise LogFormatError(
            path,
            line_number,
            f"ODOM has {len(tokens) - 1} fields; expected {ODOM_TOKEN_COUNT - 1} "
            "(x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp)",
        )
    names = ("x", "y", "theta", "tv", "rv", "accel", "ipc_timestamp")
    values = [
        _number(path, line_number, "ODOM", name, tok)
        for name, tok in zip(names, tokens[1:8], strict=True)
    ]
    _number(path, line_number, "ODOM", "logger_timestamp", tokens[9])
    check_position(path, line_number, "ODOM x y", values[0], values[1])
    return _Odom(line_number, Pose(values[0], values[1], values[2]), values[6])


def _parse_flaser(path: Path, line_number: int, tokens: list[str]) -> _Flaser:
    if len(tokens) < 2:
        raise LogFormatError(path, line_number, "FLASER without a beam count")
    try:
        beam_count = int(tokens[1])
    except ValueError:
        raise LogFormatError(
            path, line_number, f"FLASER beam count {tokens[1]!r} is not an integer"
        ) from None
    if beam_count <= 0:
        raise LogFormatError(path, line_number, f"FLASER beam count {beam_count} must be positive")
    expected = 2 + beam_count + FLASER_TAIL_TOKEN_COUNT
    if len(tokens) != expected:
        raise LogFormatError(
            path,
            line_number,
            f"FLASER with n={beam_count} needs {expected - 1} fields (n, {beam_count} ranges, "
            f"x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname "
            f"logger_timestamp); this line has {len(tokens) - 1}",
        )
    try:
        ranges = np.array(tokens[2 : 2 + beam_count], dtype=np.float64)
    except ValueError:
        bad = next(tok for tok in tokens[2 : 2 + beam_count] if not _parses(tok))
        raise LogFormatError(path, line_number, f"FLASER range {bad!r} is not a number") from None
    tail = tokens[2 + beam_count :]
    names = ("x", "y", "theta", "odom_x", "odom_y", "odom_theta", "ipc_timestamp")
    values = [
        _number(path, line_number, "FLASER", name, tok)
        for name, tok in zip(names, tail[:7], strict=True)
    ]
    _number(path, line_number, "FLASER", "logger_timestamp", tail[8])
    check_position(path, line_number, "FLASER x y", values[0], values[1])
    check_position(path, line_number, "FLASER odom_x odom_y", values[3], values[4])
    return _Flaser(
        line_number,
        ranges,
        Pose(values[0], values[1], values[2]),
        Pose(values[3], values[4], values[5]),
        values[6],
    )


def _number(path: Path, line_number: int, message: str, name: str, token: str) -> float:
    try:
        value = float(token)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise LogFormatError(
            path, line_number, f"{message} {name} {token!r} is not a finite number"
        )
    return value


def _parses(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _check_beam_count(path: Path, scan: _Flaser, beam_count: int | None) -> int:
    if beam_count is not None and len(scan.ranges_m) != beam_count:
        raise LogFormatError(
            path,
            scan.line_number,
            f"FLASER has n={len(scan.ranges_m)} beams; earlier FLASER lines have {beam_count}",
        )
    return len(scan.ranges_m)


def _is_marker(odom: _Odom, scan: _Flaser) -> bool:
    """An ODOM line that re-anchors the odometry at the scan just before it (module doc)."""
    return odom.t < scan.t and all(
        abs(a - b) <= MARKER_POSE_TOLERANCE for a, b in zip(odom.pose, scan.pose, strict=True)
    )


# -- odometry at scan time ----------------------------------------------------------------


class _OdometryWindow:
    """The recent ODOM samples of one odometry frame, and interpolation among them."""

    def __init__(self) -> None:
        self.samples: deque[tuple[float, Pose]] = deque(maxlen=ODOM_WINDOW_SAMPLES)
        self.latest_t = -math.inf

    def add(self, t: float, pose: Pose) -> None:
        self.samples.append((t, pose))
        self.latest_t = max(self.latest_t, t)

    def covers(self, t: float) -> bool:
        """True once a sample at or after ``t`` has been seen, so interpolation can bracket it."""
        return self.latest_t >= t

    def pose_at(self, t: float) -> Pose:
        """Linear in x, y and along the shorter arc in theta; the nearest sample outside."""
        before: tuple[float, Pose] | None = None
        after: tuple[float, Pose] | None = None
        for sample in self.samples:
            if sample[0] <= t and (before is None or sample[0] >= before[0]):
                before = sample
            if sample[0] >= t and (after is None or sample[0] < after[0]):
                after = sample
        if before is None:
            assert after is not None, "pose_at needs at least one sample"
            return after[1]
        if after is None or before[0] == t or after[0] == before[0]:
            return before[1]
        return interpolate_pose(before[1], after[1], (t - before[0]) / (after[0] - before[0]))


def interpolate_pose(a: Pose, b: Pose, fraction: float) -> Pose:
    """The pose a fraction of the way from a to b: linear in x and y, shorter arc in theta."""
    return Pose(
        a.x + fraction * (b.x - a.x),
        a.y + fraction * (b.y - a.y),
        wrap_angle(a.theta + fraction * wrap_angle(b.theta - a.theta)),
    )


def _steps(path: Path, survey: _Survey, max_range_m: float) -> Iterator[Observation]:
    beam_count: int | None = survey.beam_count
    pending: deque[_Flaser] = deque()  # scans waiting for an ODOM sample at or after their time
    window = _OdometryWindow()
    to_output = Pose(0.0, 0.0, 0.0)  # from the file's current ODOM frame to the chained one
    previous: _Flaser | _Odom | None = None
    last_scan_odom: Pose | None = None  # chained odometry of the latest emitted scan

    def observation(scan: _Flaser, odom: Pose) -> Observation:
        ranges = scan.ranges_m.copy()
        ranges[(ranges >= max_range_m) | (ranges <= 0.0) | ~np.isfinite(ranges)] = math.nan
        return Observation(t=scan.t, odom=odom, ranges_m=ranges)

    def resolve(scan: _Flaser) -> Observation:
        nonlocal last_scan_odom
        last_scan_odom = compose(to_output, window.pose_at(scan.t))
        return observation(scan, last_scan_odom)

    for message in _messages(path):
        if isinstance(message, _Flaser):
            beam_count = _check_beam_count(path, message, beam_count)
            if not survey.has_odom:
                yield observation(message, message.odom)
            elif window.samples and window.covers(message.t) and not pending:
                yield resolve(message)
            else:
                pending.append(message)
                if len(pending) > MAX_PENDING_SCANS:
                    # Scans outrun the ODOM lines: take the nearest sample, as at the end of
                    # the file, rather than hold them all.
                    if not window.samples:
                        raise LogFormatError(
                            path,
                            message.line_number,
                            f"{len(pending)} FLASER lines and no ODOM line yet, though the log "
                            "has ODOM lines; are its timestamps in order?",
                        )
                    yield resolve(pending.popleft())
        else:
            marker_t = (
                previous.t
                if isinstance(previous, _Flaser) and _is_marker(message, previous)
                else None
            )
            if marker_t is not None and window.samples:
                # Finish the scans of the old frame, then continue the chain in the new one.
                while pending:
                    yield resolve(pending.popleft())
                assert last_scan_odom is not None
                to_output = compose(last_scan_odom, relative(message.pose, Pose(0.0, 0.0, 0.0)))
                window = _OdometryWindow()
            window.add(message.t if marker_t is None else marker_t, message.pose)
            while pending and window.covers(pending[0].t):
                yield resolve(pending.popleft())
        previous = message
    while pending:  # after the last ODOM sample: the nearest one
        yield resolve(pending.popleft())
