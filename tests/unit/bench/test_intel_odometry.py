"""The Intel table's raw odometry row, checked against a plain reading of the log.

The corrected Intel log writes, after every FLASER, an ODOM line holding that scan's
corrected pose, stamped before the scan (0, or in 69 cases a stray small number), and
continues its ODOM stream from there with the raw increments. Dead reckoning chains
those increments; the ODOM poses as written are the reference plus one scan's
odometry. The reading here uses the standard library only (gzip, math), none of the
project's reader, pose or alignment code.
"""

from __future__ import annotations

import gzip
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from backend.bench import slam_accuracy as bench
from backend.slam.observation import Observation
from backend.slam.pose import Pose

XYTheta = tuple[float, float, float]


def relative(a: XYTheta, b: XYTheta) -> XYTheta:
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return (c * dx + s * dy, -s * dx + c * dy, b[2] - a[2])


def compose(a: XYTheta, d: XYTheta) -> XYTheta:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * d[0] - s * d[1], a[1] + s * d[0] + c * d[1], a[2] + d[2])


def rigid_ate(est: Sequence[XYTheta], ref: Sequence[XYTheta]) -> float:
    """RMS position error after the closed-form 2-D rigid fit of est onto ref (Horn)."""
    n = len(est)
    pairs = list(zip(est, ref, strict=True))
    ex, ey = sum(e[0] for e in est) / n, sum(e[1] for e in est) / n
    rx, ry = sum(r[0] for r in ref) / n, sum(r[1] for r in ref) / n
    dot = sum((e[0] - ex) * (r[0] - rx) + (e[1] - ey) * (r[1] - ry) for e, r in pairs)
    cross = sum((e[0] - ex) * (r[1] - ry) - (e[1] - ey) * (r[0] - rx) for e, r in pairs)
    turn = math.atan2(cross, dot)  # the rotation minimising the squared error
    c, s = math.cos(turn), math.sin(turn)
    squared = 0.0
    for e, r in pairs:
        x, y = e[0] - ex, e[1] - ey
        squared += (rx + c * x - s * y - r[0]) ** 2 + (ry + s * x + c * y - r[1]) ** 2
    return math.sqrt(squared / n)


def test_the_raw_odometry_row_matches_a_plain_reading_of_the_intel_log(intel_log: Path) -> None:
    assert Path(bench.INTEL_LOG) == intel_log  # the benchmark reads the same file
    reference: list[XYTheta] = []  # FLASER x y theta: the corrected poses
    as_written: list[XYTheta] = []  # the last ODOM pose before each FLASER, as the file has it
    markers = 0  # ODOM lines right after a FLASER, equal to its pose, stamped before it
    odom: XYTheta | None = None
    after_scan, scan_t = False, 0.0
    with gzip.open(intel_log, "rt") as lines:
        for line in lines:
            fields = line.split()
            if fields and fields[0] == "ODOM":
                pose = (float(fields[1]), float(fields[2]), float(fields[3]))
                if after_scan and float(fields[7]) < scan_t and pose == reference[-1]:
                    markers += 1
                odom, after_scan = pose, False
            elif fields and fields[0] == "FLASER":
                n = int(fields[1])
                x, y, theta = (float(v) for v in fields[2 + n : 5 + n])
                scan_t = float(fields[8 + n])
                assert odom is not None
                reference.append((x, y, theta))
                as_written.append(odom)
                after_scan = True
    assert len(reference) == 910
    assert markers == 910  # every scan re-anchors the ODOM stream at its corrected pose

    # Dead reckoning: from the first scan's ODOM, each scan's raw step runs from the
    # previous scan's corrected pose (where the stream restarts) to this scan's ODOM.
    dead = [as_written[0]]
    for i in range(1, len(reference)):
        dead.append(compose(dead[-1], relative(reference[i - 1], as_written[i])))
    plain_dead_reckoning = rigid_ate(dead, reference)
    plain_as_written = rigid_ate(as_written, reference)

    _, observations, poses = bench.intel_observations(None)
    baseline = bench.intel_odometry_baseline(observations, poses)
    assert baseline.ate_m == pytest.approx(plain_dead_reckoning, rel=1e-9)
    assert baseline.as_written_ate_m == pytest.approx(plain_as_written, rel=1e-9)
    # Raw odometry drifts by metres over the 45 minutes (its heading by about 3 degrees per
    # metre driven); the poses as written are never more than one scan from the reference.
    assert plain_dead_reckoning == pytest.approx(24.017, abs=1e-3)
    assert plain_as_written == pytest.approx(0.066, abs=1e-3)


def test_odometry_as_written_restarts_each_step_from_the_previous_reference_pose() -> None:
    ranges = np.array([1.0])
    odom = [Pose(0.0, 0.0, 0.0), Pose(1.0, 0.0, math.pi / 2), Pose(1.0, 1.0, math.pi / 2)]
    observations = [Observation(float(t), pose, ranges) for t, pose in enumerate(odom)]
    reference = np.array([[5.0, 5.0, 0.0], [5.0, 6.0, math.pi], [0.0, 0.0, 0.0]])
    written = bench.odometry_as_written(observations, reference)
    # Scan 1: reference 0 moved 1 m ahead and turned left; scan 2: reference 1
    # (facing -x) moved 1 m ahead.
    np.testing.assert_allclose(
        written, [[0.0, 0.0, 0.0], [6.0, 5.0, math.pi / 2], [4.0, 6.0, -math.pi]], atol=1e-12
    )
