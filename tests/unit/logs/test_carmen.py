"""CARMEN reader: odometry interpolation at scan time, beam geometry, no-return ranges, gzip,
re-anchored ("corrected") odometry, malformed lines, and the real Intel Research Lab log."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from backend.logs.base import LogFormatError
from backend.logs.carmen import (
    DEFAULT_MAX_RANGE_M,
    carmen_beam_angles_rad,
    read_carmen_log,
    read_carmen_reference_poses,
)
from backend.slam.observation import Observation
from backend.slam.pose import Pose, relative, wrap_angle


def odom(x: float, y: float, theta: float, t: float) -> str:
    return f"ODOM {x} {y} {theta} 0 0 0 {t} testhost {t}"


def flaser(
    ranges: list[float],
    t: float,
    pose: tuple[float, float, float] = (9.0, 9.0, 0.9),
    odom_pose: tuple[float, float, float] = (8.0, 8.0, 0.8),
) -> str:
    values = " ".join(str(r) for r in ranges)
    x, y, theta = pose
    ox, oy, otheta = odom_pose
    return f"FLASER {len(ranges)} {values} {x} {y} {theta} {ox} {oy} {otheta} {t} testhost {t}"


def write(tmp_path: Path, lines: list[str], name: str = "run.log") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def read_all(path: Path, **kwargs: float) -> list[Observation]:
    return list(read_carmen_log(path, **kwargs).steps)


def assert_pose(actual: Pose, expected: tuple[float, float, float], tol: float = 1e-9) -> None:
    assert actual.x == pytest.approx(expected[0], abs=tol)
    assert actual.y == pytest.approx(expected[1], abs=tol)
    assert abs(wrap_angle(actual.theta - expected[2])) < tol


def test_odometry_is_interpolated_at_the_scan_time_reading_ahead(tmp_path: Path) -> None:
    # The FLASER comes before the ODOM line after its time, as in real logs.
    path = write(
        tmp_path,
        [
            "# a comment",
            "PARAM robot_frontlaser_offset 0.0 nohost 0",
            odom(0.0, 0.0, 0.0, 1.0),
            flaser([1.0, 2.0, 3.0], 1.25),
            "NEFF 15",
            odom(1.0, 2.0, 0.5, 2.0),
        ],
    )
    (scan,) = read_all(path)
    # a quarter of the way from (0, 0, 0) to (1, 2, 0.5)
    assert_pose(scan.odom, (0.25, 0.5, 0.125))
    assert scan.t == 1.25
    assert scan.truth is None
    np.testing.assert_array_equal(scan.ranges_m, [1.0, 2.0, 3.0])


def test_heading_is_interpolated_along_the_shorter_arc_across_pi(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        [odom(0.0, 0.0, 3.0, 0.0), flaser([1.0], 0.25), odom(0.0, 0.0, -3.0, 1.0)],
    )
    (scan,) = read_all(path)
    # from 3.0 to -3.0 the short way is +0.2832 rad through pi, not -6 rad through 0
    expected = 3.0 + 0.25 * (2.0 * math.pi - 6.0)
    assert_pose(scan.odom, (0.0, 0.0, expected))
    assert abs(scan.odom.theta) > 3.0


def test_scans_outside_the_odometry_use_the_nearest_sample(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        [
            flaser([1.0], 0.5),
            odom(1.0, 0.0, 0.1, 1.0),
            odom(2.0, 0.0, 0.2, 2.0),
            flaser([1.0], 3.0),
        ],
    )
    before, after = read_all(path)
    assert_pose(before.odom, (1.0, 0.0, 0.1))
    assert_pose(after.odom, (2.0, 0.0, 0.2))
    assert [before.t, after.t] == [0.5, 3.0]


def test_without_odom_lines_the_flaser_odometry_is_used(tmp_path: Path) -> None:
    path = write(tmp_path, [flaser([1.0], 1.0, odom_pose=(0.5, -0.5, 0.25))])
    log = read_carmen_log(path)
    (scan,) = list(log.steps)
    assert_pose(scan.odom, (0.5, -0.5, 0.25))
    assert "no ODOM" in log.header.meta["odometry"]


def test_ranges_at_or_beyond_max_or_not_positive_are_no_return(tmp_path: Path) -> None:
    path = write(tmp_path, [odom(0, 0, 0, 0.0), flaser([1.0, 81.83, 0.0, 50.0, 49.9, -1.0], 0.0)])
    (scan,) = read_all(path)
    assert DEFAULT_MAX_RANGE_M == 50.0
    np.testing.assert_array_equal(np.isnan(scan.ranges_m), [False, True, True, True, False, True])
    assert scan.ranges_m[4] == 49.9
    (clipped,) = read_all(path, max_range_m=10.0)
    np.testing.assert_array_equal(np.isnan(clipped.ranges_m), [False, True, True, True, True, True])


def test_header_describes_a_180_degree_front_laser(tmp_path: Path) -> None:
    path = write(tmp_path, [odom(0, 0, 0, 0.0), flaser([1.0] * 180, 0.0)])
    sensor = read_carmen_log(path).header.sensor
    assert sensor.kind == "carmen-flaser"
    assert sensor.beam_count == 180
    assert sensor.max_range_m == DEFAULT_MAX_RANGE_M
    assert sensor.noise_sd_m == pytest.approx(0.03)
    angles_deg = np.degrees(sensor.beam_angles_rad)
    np.testing.assert_allclose(angles_deg, np.arange(-90.0, 90.0, 1.0), atol=1e-9)
    assert carmen_beam_angles_rad(4) == pytest.approx(
        (-math.pi / 2, -math.pi / 4, 0.0, math.pi / 4)
    )


def test_gzip_is_detected_by_content_not_by_name(tmp_path: Path) -> None:
    lines = [odom(0, 0, 0, 1.0), flaser([1.0, 2.0], 1.5), odom(2.0, 0, 0, 2.0)]
    plain = read_all(write(tmp_path, lines))
    packed = tmp_path / "run.clf"  # no .gz in the name
    packed.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    (scan,) = read_all(packed)
    assert scan.t == plain[0].t
    assert_pose(scan.odom, (1.0, 0.0, 0.0))
    np.testing.assert_array_equal(scan.ranges_m, plain[0].ranges_m)


def test_truncated_gzip_is_a_log_format_error(tmp_path: Path) -> None:
    lines = [odom(0, 0, 0, float(i)) for i in range(2000)] + [flaser([1.0], 5.0)]
    data = gzip.compress(("\n".join(lines) + "\n").encode())
    path = tmp_path / "cut.log.gz"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogFormatError, match="decompress"):
        read_all(path)


def test_reanchored_odometry_is_chained_so_no_correction_leaks_in(tmp_path: Path) -> None:
    # A "corrected" log: after each FLASER an ODOM line stamped 0 carries the corrected pose
    # and the ODOM stream continues from it.
    corrected_1 = (1.1, 0.1, 0.05)
    step = Pose(1.0, 0.0, 0.0)  # the raw odometry between the two scans: 1 m straight on
    c = math.cos(corrected_1[2])
    s = math.sin(corrected_1[2])
    after = (corrected_1[0] + c * step.x, corrected_1[1] + s * step.x, corrected_1[2])
    path = write(
        tmp_path,
        [
            odom(0.0, 0.0, 0.0, 0.0),
            odom(1.0, 0.0, 0.0, 1.0),
            flaser([1.0], 1.0, pose=corrected_1, odom_pose=corrected_1),
            odom(*corrected_1, 0.0),  # the re-anchoring marker
            "NEFF 14.9",
            odom(*after, 2.0),
            flaser([1.0], 2.0, pose=(2.3, 0.2, 0.1), odom_pose=(2.3, 0.2, 0.1)),
            odom(2.3, 0.2, 0.1, 0.0),
        ],
    )
    log = read_carmen_log(path)
    assert log.header.meta["odometry_reanchored"] is True
    first, second = list(log.steps)
    assert_pose(first.odom, (1.0, 0.0, 0.0))
    assert_pose(second.odom, (2.0, 0.0, 0.0))  # raw odometry: 1 m + 1 m straight on
    assert_pose(relative(first.odom, second.odom), step)


def test_reference_poses_are_the_flaser_poses(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        [
            odom(0, 0, 0, 0.0),
            flaser([1.0], 1.0, pose=(1.0, 2.0, 0.3)),
            flaser([1.0], 2.0, pose=(1.5, 2.5, -0.3)),
        ],
    )
    assert read_carmen_reference_poses(path) == [
        (1.0, Pose(1.0, 2.0, 0.3)),
        (2.0, Pose(1.5, 2.5, -0.3)),
    ]


GOOD_ODOM = odom(0, 0, 0, 0.0)
GOOD_FLASER = flaser([1.0, 2.0], 0.5)


@pytest.mark.parametrize(
    ("bad_line", "problem"),
    [
        ("ODOM 0 0 0 0 0 0 1.0 host", "ODOM has 8 fields; expected 9"),
        ("ODOM 0 zero 0 0 0 0 1.0 host 1.0", "ODOM y 'zero' is not a finite number"),
        ("ODOM 0 0 0 0 0 0 nan host 1.0", "ODOM ipc_timestamp 'nan'"),
        ("FLASER 2 1.0 2.0 0 0 0 0 0 0 1.0 host", "needs 12 fields (n, 2 ranges"),
        ("FLASER 3 1.0 2.0 0 0 0 0 0 0 1.0 host 1.0", "needs 13 fields"),
        ("FLASER two 1.0 2.0 0 0 0 0 0 0 1.0 host 1.0", "beam count 'two'"),
        ("FLASER 0 0 0 0 0 0 0 1.0 host 1.0", "must be positive"),
        ("FLASER 2 1.0 x 0 0 0 0 0 0 1.0 host 1.0", "FLASER range 'x' is not a number"),
        ("FLASER 2 1.0 2.0 0 0 0 0 0 0 later host 1.0", "FLASER ipc_timestamp 'later'"),
        (flaser([1.0, 2.0, 3.0], 2.0), "n=3 beams; earlier FLASER lines have 2"),
    ],
)
def test_malformed_lines_name_their_line_number(
    tmp_path: Path, bad_line: str, problem: str
) -> None:
    path = write(tmp_path, [GOOD_ODOM, GOOD_FLASER, "", "NEFF 3", bad_line, GOOD_ODOM])
    with pytest.raises(LogFormatError) as caught:
        read_all(path)
    assert caught.value.line_number == 5
    assert problem in caught.value.problem
    assert f"line 5: {caught.value.problem}" in str(caught.value)


def test_a_malformed_first_scan_fails_when_the_log_is_opened(tmp_path: Path) -> None:
    path = write(tmp_path, [GOOD_ODOM, "FLASER 2 1.0 0 0 0 0 0 0 1.0 host 1.0"])
    with pytest.raises(LogFormatError) as caught:
        read_carmen_log(path)
    assert caught.value.line_number == 2


def test_a_log_without_flaser_lines_is_rejected(tmp_path: Path) -> None:
    path = write(tmp_path, ["# only odometry", GOOD_ODOM, GOOD_ODOM])
    with pytest.raises(LogFormatError, match="no FLASER line"):
        read_carmen_log(path)


def test_reference_poses_report_malformed_lines(tmp_path: Path) -> None:
    path = write(tmp_path, [GOOD_FLASER, "FLASER 2 1.0 2.0 0 0 0 0 0 0 1.0 host"])
    with pytest.raises(LogFormatError) as caught:
        read_carmen_reference_poses(path)
    assert caught.value.line_number == 2


def test_the_intel_research_lab_log(intel_log: Path) -> None:
    log = read_carmen_log(intel_log)
    assert log.header.sensor.beam_count == 180
    assert log.header.meta["odometry_reanchored"] is True
    scans = list(log.steps)
    assert len(scans) == 910
    assert scans[0].t == pytest.approx(32.9068)
    assert scans[-1].t == pytest.approx(2683.77)
    times = np.array([scan.t for scan in scans])
    # FLASER ipc_timestamps are kept unchanged; the file itself has four small steps back.
    backwards = np.diff(times)[np.diff(times) < 0]
    assert len(backwards) == 4
    assert np.all(backwards > -1.0)
    assert all(scan.ranges_m.shape == (180,) for scan in scans)
    all_ranges = np.concatenate([scan.ranges_m for scan in scans])
    assert np.nanmax(all_ranges) < DEFAULT_MAX_RANGE_M
    assert 0.0 < np.isnan(all_ranges).mean() < 0.2
    # Scan 1: the ODOM line stamped with the scan's own time (line 174 of the file).
    assert_pose(scans[0].odom, (0.698035, -0.0132843, -0.460915))
    # Scan 2: the raw increment from the corrected pose of scan 1 to the ODOM at scan 2
    # (lines 175/176 and 186 of the file), not the jump to the re-anchored stream.
    expected_step = relative(
        Pose(0.600266, -0.0320327, -0.354665), Pose(0.60258, -0.034798, -0.920053)
    )
    assert_pose(relative(scans[0].odom, scans[1].odom), expected_step)

    reference = read_carmen_reference_poses(intel_log)
    assert len(reference) == 910
    assert reference[0] == (32.9068, Pose(0.600266, -0.0320327, -0.354665))
    assert [t for t, _ in reference] == [scan.t for scan in scans]
