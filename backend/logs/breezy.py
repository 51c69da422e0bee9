"""BreezySLAM / CoreSLAM ``.dat`` logs of the Paris Mines Tech rover (``exp1.dat``, ``exp2.dat``).

One line per scan, whitespace separated, 707 tokens (BreezySLAM's reference loader,
``examples/mines.py::load_data``, ignores the last one):

    tok[0]        timestamp, microseconds
    tok[2] tok[3] left / right wheel encoder counts (absolute)
    tok[24:706]   682 ranges of a Hokuyo URG-04LX, millimetres
    (the other tokens are not used)

What the reader makes of it, and why:

* ``t`` is the timestamp in **seconds** (microseconds / 1e6), not copied unchanged:
  seconds are the project's unit and the SLAM engine and trajectory CSV rely on it.
  The origin is kept (exp1 starts at t = 212.387282 s).
* ``odom`` integrates the wheel counts with WheelOdometry from (0, 0, 0) at the first
  line. mines.py converts counts with ``degrees = ticks * 180/2000`` and BreezySLAM's
  WheeledVehicle then uses ``dxy = r*(dl+dr)`` and ``dtheta = (r/half_axle)*(dr-dl)``
  (both twice the textbook formulas, which the halved degrees cancel). That is the
  textbook differential drive with 2000 counts per wheel revolution, wheel radius
  77 mm (diameter 154 mm) and half axle 165 mm (axle track 330 mm).
* Beam angles: BreezySLAM places beam i at ``-120 + i*240/681`` degrees (scan_update_xy
  in coreslam.c) and rotates scan points counter-clockwise by the robot heading, with
  the heading growing when the right wheel runs ahead. So beam 0 looks 120 degrees to
  the right, the index grows counter-clockwise, as in REP 103.
* Ranges: the URG-04LX reports values below 20 mm as codes. 0 means no echo, and
  BreezySLAM's ``scan_update`` (coreslam.c) clears free space to the no-detection
  distance for it, as for readings at or beyond 4000 mm: both are NaN ("no return").
  The other codes (1, 2, 6, 7, 8, 10, 15 appear in exp1: strong reflections,
  disagreeing neighbours) are failed readings, often right at a wall, which BreezySLAM
  skips; read as "no return" they would clear 4 m of free space through that wall. They
  keep their value in metres, which is below the sensor's ``min_range_m`` (20 mm), and
  so a reading the engine neither marks nor clears with (docs/formats.md).
* Detection margin: BreezySLAM's MinesLaser skips 70 beams at each end (they see the
  rover itself and are nearly always 0). By default all 682 beams are returned as
  recorded (their NaNs would read as free space to 4 m); ``trim_margin=True`` keeps
  only the beams BreezySLAM uses (71..611, 541 beams) with their angles.
* The laser sits 145 mm ahead of the axle centre (MinesLaser offset).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from backend.logs.base import LogFormatError, LogHeader, RecordedLog
from backend.logs.text_lines import check_position, numbered_lines
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.odometry import WheelOdometry

BEAM_COUNT = 682
TOKEN_COUNT = 707  # 24 leading fields, 682 ranges, one trailing field
FIRST_RANGE_TOKEN = 24
FIELD_OF_VIEW_DEG = 240.0
DETECTION_MARGIN_BEAMS = 70
MIN_VALID_RANGE_MM = 20.0  # URG-04LX: smaller values are codes
NO_ECHO_CODE = 0  # the one code that means "nothing in range"
NO_DETECTION_RANGE_MM = 4000.0
LASER_OFFSET_M = (0.145, 0.0)
RANGE_NOISE_SD_M = 0.03  # URG-04LX: +-30 mm up to 1 m, 3 % beyond
MICROSECONDS_PER_SECOND = 1e6

MINES_ROVER = RobotGeometry(
    wheel_diameter_m=0.154,
    axle_track_m=0.330,
    radius_m=0.25,
    encoder_counts_per_rev=2000,
)
"""The Paris Mines Tech rover as the textbook differential drive (module doc); its footprint
radius is not published, 0.25 m is a guess that only matters for collision checks."""


def breezy_beam_angles_rad(trim_margin: bool = False) -> tuple[float, ...]:
    """Beam angles in the robot frame, BreezySLAM's convention: -120 + i*240/681 degrees."""
    step_deg = FIELD_OF_VIEW_DEG / (BEAM_COUNT - 1)
    indices = _beam_indices(trim_margin)
    return tuple(math.radians(-0.5 * FIELD_OF_VIEW_DEG + i * step_deg) for i in indices)


def _beam_indices(trim_margin: bool) -> range:
    if trim_margin:  # coreslam.c scan_update: i from margin+1 to size-margin-1
        return range(DETECTION_MARGIN_BEAMS + 1, BEAM_COUNT - DETECTION_MARGIN_BEAMS)
    return range(BEAM_COUNT)


def read_breezy_log(path: str | Path, *, trim_margin: bool = False) -> RecordedLog:
    """Open a BreezySLAM ``.dat`` log; steps stream lazily, a malformed line raises
    LogFormatError with its line number."""
    path = Path(path)
    sensor = SensorGeometry(
        kind="urg-04lx",
        beam_angles_rad=breezy_beam_angles_rad(trim_margin),
        max_range_m=NO_DETECTION_RANGE_MM / 1000.0,
        min_range_m=MIN_VALID_RANGE_MM / 1000.0,
        noise_sd_m=RANGE_NOISE_SD_M,
        offset_m=LASER_OFFSET_M,
    )
    meta = {
        "source": "breezyslam",
        "file": path.name,
        "time": "tok[0] microseconds / 1e6, seconds",
        "beam_angles": "-120 + i*240/681 degrees, counter-clockwise from the right",
        "detection_margin": DETECTION_MARGIN_BEAMS,
        "margin_trimmed": trim_margin,
    }
    header = LogHeader(sensor=sensor, robot=MINES_ROVER, meta=meta)
    path.open("rb").close()  # a missing or unreadable file fails here, not at the first step
    return RecordedLog(header, _steps(path, _beam_indices(trim_margin)))


def _steps(path: Path, beams: range) -> Iterator[Observation]:
    odometry = WheelOdometry(
        MINES_ROVER.wheel_diameter_m,
        MINES_ROVER.axle_track_m,
        MINES_ROVER.encoder_counts_per_rev,
    )
    previous_us = -math.inf
    seen = False
    line_number = 0
    with path.open("r", encoding="utf-8", errors="replace") as lines:
        for line_number, line in numbered_lines(lines, path):
            tokens = line.split()
            if not tokens:
                continue
            timestamp_us, left, right, ranges_mm = parse_breezy_line(path, line_number, tokens)
            if timestamp_us < previous_us:
                raise LogFormatError(
                    path,
                    line_number,
                    f"time goes backwards ({timestamp_us:.0f} us after {previous_us:.0f} us)",
                )
            previous_us = timestamp_us
            seen = True
            pose = odometry.update(left, right)
            check_position(path, line_number, "the odometry", pose.x, pose.y)
            kept_mm = ranges_mm[beams.start : beams.stop]
            no_return = (kept_mm == NO_ECHO_CODE) | (kept_mm >= NO_DETECTION_RANGE_MM)
            ranges_m = np.where(no_return, math.nan, kept_mm / 1000.0)  # codes stay < min
            yield Observation(
                t=timestamp_us / MICROSECONDS_PER_SECOND, odom=pose, ranges_m=ranges_m
            )
    if not seen:
        raise LogFormatError(path, max(line_number, 1), "the file has no scan lines")


def parse_breezy_line(
    path: str | Path, line_number: int, tokens: list[str]
) -> tuple[float, float, float, np.ndarray]:
    """(timestamp µs, left counts, right counts, 682 ranges in mm) of one line."""
    if len(tokens) != TOKEN_COUNT:
        raise LogFormatError(
            path,
            line_number,
            f"expected {TOKEN_COUNT} whitespace-separated values (timestamp, odometry, "
            f"{BEAM_COUNT} ranges in mm, trailer); this line has {len(tokens)}",
        )
    try:
        values = np.array(tokens[: FIRST_RANGE_TOKEN + BEAM_COUNT], dtype=np.float64)
    except ValueError:
        index, bad = next(
            (i, tok)
            for i, tok in enumerate(tokens[: FIRST_RANGE_TOKEN + BEAM_COUNT])
            if not _parses(tok)
        )
        raise LogFormatError(
            path, line_number, f"value {index + 1} ({bad!r}) is not a number"
        ) from None
    if not np.all(np.isfinite(values)):
        index = int(np.flatnonzero(~np.isfinite(values))[0])
        raise LogFormatError(
            path, line_number, f"value {index + 1} ({tokens[index]!r}) is not a finite number"
        )
    ranges_mm = values[FIRST_RANGE_TOKEN:]
    if np.any(ranges_mm < 0):
        index = FIRST_RANGE_TOKEN + int(np.flatnonzero(ranges_mm < 0)[0])
        raise LogFormatError(
            path, line_number, f"value {index + 1} ({tokens[index]!r}) is a negative range"
        )
    return float(values[0]), float(values[2]), float(values[3]), ranges_mm


def _parses(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True
