"""BreezySLAM reader: wheel-tick odometry, time in seconds, URG-04LX beams and no-return codes,
malformed lines, and the real exp1.dat log."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from backend.logs.base import LogFormatError
from backend.logs.breezy import BEAM_COUNT, read_breezy_log
from backend.slam.observation import Observation
from backend.slam.occupancy_mapping import InverseSensorModel, free_cells

WHEEL_RADIUS_MM = 77.0  # mines.py: Rover = WheeledVehicle(77, 165), 2000 ticks per cycle
HALF_AXLE_MM = 165.0


def line(
    t_us: int, left: float | str, right: float | str, ranges_mm: Sequence[float] | None = None
) -> str:
    ranges = [1000.0] * BEAM_COUNT if ranges_mm is None else list(ranges_mm)
    fields = [str(t_us), "0", str(left), str(right)] + ["0"] * 20 + [str(r) for r in ranges]
    return " ".join(fields) + " 0"


def write(tmp_path: Path, lines: list[str], name: str = "run.dat") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def read_all(path: Path) -> list[Observation]:
    return list(read_breezy_log(path).steps)


def breezy_pose_change(left_ticks: float, right_ticks: float) -> tuple[float, float]:
    """BreezySLAM's own formulas (mines.py + vehicles.py): (dxy metres, dtheta radians)."""
    left_deg = left_ticks * 180.0 / 2000.0
    right_deg = right_ticks * 180.0 / 2000.0
    dxy_mm = WHEEL_RADIUS_MM * (math.radians(left_deg) + math.radians(right_deg))
    dtheta_deg = (WHEEL_RADIUS_MM / HALF_AXLE_MM) * (right_deg - left_deg)
    return dxy_mm / 1000.0, math.radians(dtheta_deg)


def test_equal_ticks_drive_a_straight_line_of_the_expected_length(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        [line(1_000_000 + k * 100_000, 5000 + 2000 * k, 7000 + 2000 * k) for k in range(4)],
    )
    scans = read_all(path)
    # 3 steps of one wheel revolution (2000 ticks) each: 3 * pi * 154 mm
    assert scans[0].odom == (0.0, 0.0, 0.0)
    assert scans[-1].odom.x == pytest.approx(3 * math.pi * 0.154)
    assert scans[-1].odom.y == pytest.approx(0.0, abs=1e-12)
    assert scans[-1].odom.theta == pytest.approx(0.0, abs=1e-12)
    assert scans[-1].odom.x == pytest.approx(3 * breezy_pose_change(2000, 2000)[0])


def test_opposite_ticks_rotate_in_place_by_the_expected_angle(tmp_path: Path) -> None:
    path = write(tmp_path, [line(0, 1000, 1000), line(100_000, 1000 - 500, 1000 + 500)])
    _, turned = read_all(path)
    # each wheel 500 ticks = a quarter revolution = pi*154/4 mm, over a 330 mm axle track
    expected_rad = 2 * (math.pi * 0.154 / 4) / 0.330
    assert turned.odom.theta == pytest.approx(expected_rad)
    assert turned.odom.theta == pytest.approx(breezy_pose_change(-500, 500)[1])
    assert math.hypot(turned.odom.x, turned.odom.y) == pytest.approx(0.0, abs=1e-12)


def test_right_wheel_ahead_turns_left_counter_clockwise(tmp_path: Path) -> None:
    path = write(tmp_path, [line(0, 0, 0), line(100_000, 1000, 1400)])
    _, moved = read_all(path)
    assert moved.odom.theta > 0
    assert moved.odom.y > 0


def test_time_is_converted_from_microseconds_to_seconds(tmp_path: Path) -> None:
    path = write(tmp_path, [line(212_387_282, 0, 0), line(212_484_734, 0, 0)])
    assert [scan.t for scan in read_all(path)] == [212.387282, 212.484734]


def test_no_echo_and_no_detection_are_no_return_other_codes_are_failed_readings(
    tmp_path: Path,
) -> None:
    ranges = [1000.0] * BEAM_COUNT
    ranges[:6] = [0, 7, 19, 20, 3999, 4000]
    (scan,) = read_all(write(tmp_path, [line(0, 0, 0, ranges)]))
    sensor = read_breezy_log(write(tmp_path, [line(0, 0, 0)], "header.dat")).header.sensor
    assert scan.ranges_m.shape == (BEAM_COUNT,)
    np.testing.assert_array_equal(
        np.isnan(scan.ranges_m[:6]), [True, False, False, False, False, True]
    )
    # Codes 7 and 19 keep their value, below the sensor's minimum range: failed readings.
    assert scan.ranges_m[1] == pytest.approx(0.007)
    assert scan.ranges_m[2] == pytest.approx(0.019)
    assert scan.ranges_m[1] < sensor.min_range_m and scan.ranges_m[2] < sensor.min_range_m
    assert scan.ranges_m[3] == pytest.approx(0.020)
    assert scan.ranges_m[4] == pytest.approx(3.999)
    assert scan.ranges_m[6] == pytest.approx(1.0)


def test_a_failed_reading_clears_no_free_space_but_no_echo_clears_to_the_range(
    tmp_path: Path,
) -> None:
    """The point of keeping the codes apart: a failed reading at a wall must not clear
    four metres of free space through it."""
    resolution_m = 0.05
    for code, clears in ((7, False), (0, True)):
        raw: list[float] = [1] * BEAM_COUNT  # code 1 (a failed reading) on every beam ...
        raw[BEAM_COUNT // 2] = code  # ... and the code under test straight ahead
        log = read_breezy_log(write(tmp_path, [line(0, 0, 0, raw)], f"code{code}.dat"))
        (scan,) = log.steps
        fx, fy = free_cells(
            np.zeros(3), scan.ranges_m, log.header.sensor, resolution_m, InverseSensorModel()
        )
        if clears:
            reach_m = np.hypot(fx + 0.5, fy + 0.5).max() * resolution_m
            assert reach_m > 3.9  # to the 4 m no-detection range, from the laser's offset
        else:
            assert fx.size == 0


def test_header_beams_run_counter_clockwise_over_240_degrees(tmp_path: Path) -> None:
    header = read_breezy_log(write(tmp_path, [line(0, 0, 0)])).header
    sensor = header.sensor
    assert sensor.beam_count == 682
    angles_deg = np.degrees(sensor.beam_angles_rad)
    assert angles_deg[0] == pytest.approx(-120.0)
    assert angles_deg[-1] == pytest.approx(120.0)
    assert np.all(np.diff(angles_deg) == pytest.approx(240.0 / 681.0))
    assert sensor.offset_m == (0.145, 0.0)
    assert sensor.max_range_m == 4.0
    assert header.robot is not None
    assert header.robot.encoder_counts_per_rev == 2000
    assert header.meta["source"] == "breezyslam"


def test_trim_margin_keeps_the_beams_breezyslam_uses(tmp_path: Path) -> None:
    ranges = list(range(100, 100 + BEAM_COUNT))
    log = read_breezy_log(write(tmp_path, [line(0, 0, 0, ranges)]), trim_margin=True)
    (scan,) = list(log.steps)
    assert log.header.sensor.beam_count == 541 == scan.ranges_m.shape[0]
    assert scan.ranges_m[0] == pytest.approx((100 + 71) / 1000.0)
    assert scan.ranges_m[-1] == pytest.approx((100 + 611) / 1000.0)
    assert math.degrees(log.header.sensor.beam_angles_rad[0]) == pytest.approx(
        -120 + 71 * 240 / 681
    )


@pytest.mark.parametrize(
    ("bad_line", "problem"),
    [
        (line(300_000, 0, 0)[: -len(" 0")], "this line has 706"),
        (line(300_000, 0, 0).replace(" 1000.0 ", " far ", 1), "value 25 ('far') is not a number"),
        (line(300_000, "x", 0), "value 3 ('x') is not a number"),
        (
            line(300_000, 0, 0, [-5.0] + [1000.0] * (BEAM_COUNT - 1)),
            "value 25 ('-5.0') is a negative range",
        ),
        (line(300_000, 0, 0).replace("1000.0", "inf", 1), "not a finite number"),
        (line(100_000, 0, 0), "time goes backwards"),
    ],
)
def test_malformed_lines_name_their_line_number(
    tmp_path: Path, bad_line: str, problem: str
) -> None:
    path = write(tmp_path, [line(0, 0, 0), "", line(200_000, 0, 0), bad_line, line(400_000, 0, 0)])
    with pytest.raises(LogFormatError) as caught:
        read_all(path)
    assert caught.value.line_number == 4
    assert problem in caught.value.problem


def test_an_empty_file_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no scan lines"):
        read_all(write(tmp_path, [""]))


def test_a_missing_file_fails_when_opened(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_breezy_log(tmp_path / "absent.dat")


def test_the_breezyslam_exp1_log(breezy_exp1: Path) -> None:
    scans = read_all(breezy_exp1)
    assert len(scans) == 756
    assert all(scan.ranges_m.shape == (682,) for scan in scans)
    assert scans[0].t == pytest.approx(212.387282)
    assert scans[-1].t == pytest.approx(287.007421)
    assert np.all(np.diff([scan.t for scan in scans]) > 0)
    assert scans[0].odom == (0.0, 0.0, 0.0)
    # The rover drives several metres; its odometry never jumps more than 0.5 m per scan.
    steps_m = np.hypot(
        np.diff([scan.odom.x for scan in scans]), np.diff([scan.odom.y for scan in scans])
    )
    assert 5.0 < steps_m.sum() < 100.0
    assert steps_m.max() < 0.5
    all_ranges = np.concatenate([scan.ranges_m for scan in scans])
    codes_mm = np.round(all_ranges[all_ranges < 0.020] * 1000.0)
    assert codes_mm.size > 0 and set(codes_mm.tolist()) <= set(range(1, 20))
    assert np.nanmin(all_ranges[all_ranges >= 0.020]) >= 0.020
    assert np.nanmax(all_ranges) < 4.0
