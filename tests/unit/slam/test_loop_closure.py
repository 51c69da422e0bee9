"""Loop closure: a drifted path around a ring corridor is pulled back when the robot returns,
a path that never returns is left alone, and bad input is refused."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from PIL import Image, ImageDraw

from backend.sim.raycast import RayCaster
from backend.sim.world import world_from_image
from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.loop_closure import LoopCloser
from backend.slam.pose import wrap_angles
from backend.slam.settings import SlamSettings

SENSOR = SensorGeometry("ir", TURRET_ANGLES_RAD, max_range_m=0.7, noise_sd_m=0.01)
MOTION = SlamSettings().motion_model()  # the engine's, which the sequential weight is set for


def ring_world() -> RayCaster:
    """A 2 x 2 m room with a 1.2 x 1.2 m block in the middle and a few bumps on the walls
    (so that places along the corridor differ): a ring corridor 40 cm wide."""
    image = Image.new("L", (200, 200), 255)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, 199, 199), outline=0, width=3)
    draw.rectangle((40, 40, 159, 159), fill=0)
    for box in ((90, 3, 97, 12), (3, 120, 12, 126), (187, 60, 196, 70), (150, 187, 156, 196)):
        draw.rectangle(box, fill=0)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return RayCaster(world_from_image(out.getvalue(), resolution_m=0.01))


def ring_path(laps: float = 1.1, step_m: float = 0.08) -> np.ndarray:
    """Poses down the middle of the corridor (0.2 m from the outer wall), anticlockwise."""
    corners = [(0.2, 0.2), (1.8, 0.2), (1.8, 1.8), (0.2, 1.8)]
    poses = []
    total = laps * 4 * 1.6
    distance = 0.0
    while distance < total:
        side = int(distance // 1.6) % 4
        along = distance % 1.6
        (x0, y0), (x1, y1) = corners[side], corners[(side + 1) % 4]
        heading = math.atan2(y1 - y0, x1 - x0)
        poses.append((x0 + along * math.cos(heading), y0 + along * math.sin(heading), heading))
        distance += step_m
    return np.array(poses)


def scans_along(caster: RayCaster, truth: np.ndarray) -> list[np.ndarray]:
    rng = np.random.default_rng(2)
    scans = []
    for x, y, theta in truth:
        ranges = caster.cast_rays(x, y, theta + np.asarray(SENSOR.beam_angles_rad), 0.8)
        ranges = ranges + rng.normal(scale=0.005, size=ranges.shape)
        scans.append(np.where(ranges < SENSOR.max_range_m, ranges, np.nan))
    return scans


def in_start_frame(poses: np.ndarray) -> np.ndarray:
    """Poses relative to the first (the map frame of the filter)."""
    x0, y0, t0 = poses[0]
    c, s = math.cos(t0), math.sin(t0)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    theta = wrap_angles(poses[:, 2] - t0)
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, theta])


def drifted(truth: np.ndarray, degrees_per_step: float) -> np.ndarray:
    """The path a filter with a steady heading drift would report (same steps, turned)."""
    out = [truth[0].copy()]
    for k in range(1, len(truth)):
        a, b = truth[k - 1], truth[k]
        c, s = math.cos(a[2]), math.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        local = (c * dx + s * dy, -s * dx + c * dy, b[2] - a[2] + math.radians(degrees_per_step))
        p = out[-1]
        cp, sp = math.cos(p[2]), math.sin(p[2])
        out.append(
            np.array(
                [
                    p[0] + cp * local[0] - sp * local[1],
                    p[1] + sp * local[0] + cp * local[1],
                    p[2] + local[2],
                ]
            )
        )
    return np.array(out)


def rms_m(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def test_a_drifted_loop_is_closed_where_the_robot_returns() -> None:
    truth = in_start_frame(ring_path())
    world_truth = ring_path()
    scans = scans_along(ring_world(), world_truth)
    path = drifted(truth, 0.08)  # 6 degrees by the return, as in the loops world
    closer = LoopCloser(SENSOR, MOTION)
    closed = closer.close_loops(path, path.copy(), scans)
    assert closer.loops_closed >= 1
    np.testing.assert_array_equal(closed[0], path[0])  # the map frame's origin stays
    assert rms_m(path, truth) > 0.05
    assert rms_m(closed, truth) < rms_m(path, truth) / 3
    end_before = math.dist(path[-1, :2], truth[-1, :2])
    assert math.dist(closed[-1, :2], truth[-1, :2]) < end_before / 3


def test_a_path_that_never_comes_back_is_left_alone() -> None:
    world_truth = ring_path(laps=0.6)
    truth = in_start_frame(world_truth)
    path = drifted(truth, 0.08)
    closer = LoopCloser(SENSOR, MOTION)
    closed = closer.close_loops(path, path.copy(), scans_along(ring_world(), world_truth))
    assert closer.loops_closed == 0
    np.testing.assert_array_equal(closed, path)


def test_path_odometry_and_scans_must_match() -> None:
    with pytest.raises(ValueError, match="one row per scan"):
        LoopCloser(SENSOR, MOTION).close_loops(
            np.zeros((4, 3)), np.zeros((3, 3)), [np.zeros(36)] * 4
        )
