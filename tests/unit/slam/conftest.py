"""A tiny synthetic world for SLAM tests: a walled room rasterised with numpy and a ray march.

Independent of backend.sim on purpose, so the SLAM tests check the filter
against geometry they build themselves.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from backend.slam.geometry import TURRET_ANGLES_RAD, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose, compose

RES_M = 0.01
ORIGIN_M = (-0.4, -0.4)


@dataclass(frozen=True)
class Room:
    walls: np.ndarray  # bool (rows up, cols): row = floor((y - y0) / res)
    origin_m: tuple[float, float]
    resolution_m: float

    def cast(self, pose: Pose, angles_rad: np.ndarray, max_range_m: float) -> np.ndarray:
        """Ranges by a fine ray march; NaN when no wall within max_range_m."""
        out = np.full(len(angles_rad), np.nan)
        steps = np.arange(0.0, max_range_m, self.resolution_m / 4)
        for i, a in enumerate(angles_rad):
            a = pose.theta + a
            c = np.floor((pose.x + steps * math.cos(a) - self.origin_m[0]) / self.resolution_m)
            r = np.floor((pose.y + steps * math.sin(a) - self.origin_m[1]) / self.resolution_m)
            c, r = c.astype(int), r.astype(int)
            inside = (c >= 0) & (c < self.walls.shape[1]) & (r >= 0) & (r < self.walls.shape[0])
            hit = (
                ~inside
                | self.walls[
                    np.clip(r, 0, self.walls.shape[0] - 1), np.clip(c, 0, self.walls.shape[1] - 1)
                ]
            )
            first = np.flatnonzero(hit)
            if first.size:
                out[i] = steps[first[0]]
        return out

    def is_wall(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = np.floor((x - self.origin_m[0]) / self.resolution_m).astype(int)
        r = np.floor((y - self.origin_m[1]) / self.resolution_m).astype(int)
        inside = (c >= 0) & (c < self.walls.shape[1]) & (r >= 0) & (r < self.walls.shape[0])
        out = np.ones(np.shape(x), dtype=bool)
        out[inside] = self.walls[r[inside], c[inside]]
        return out


def make_room() -> Room:
    """2.0 m x 1.6 m with 3 cm walls, a pillar in the middle and a stub wall."""
    walls = np.zeros((160, 200), dtype=bool)
    walls[:3, :] = walls[-3:, :] = True
    walls[:, :3] = walls[:, -3:] = True
    walls[70:90, 70:130] = True
    walls[100:103, 150:200] = True
    return Room(walls, ORIGIN_M, RES_M)


IR_SENSOR = SensorGeometry("ir", TURRET_ANGLES_RAD, max_range_m=0.7, noise_sd_m=0.01)


def make_run(
    seed: int = 1,
    laps: int = 2,
    odom_noise: float = 1.0,
    start_odom: Pose = Pose(0.0, 0.0, 0.0),
) -> list[Observation]:
    """A loop around the pillar: stop-and-scan every 5 cm and every 15° of turning.

    Odometry gets 3 % distance and 5 % turn noise (times ``odom_noise``) and is
    expressed relative to ``start_odom`` (the odometry frame need not be the map frame).
    """
    rng = np.random.default_rng(seed)
    room = make_room()
    moves = (
        [(0.05, 0.0)] * 24
        + [(0.0, math.pi / 12)] * 6
        + [(0.05, 0.0)] * 16
        + [(0.0, math.pi / 12)] * 6
    ) * laps
    truth = [Pose(0.0, 0.0, 0.0)]
    odom = [start_odom]
    for d, r in moves:
        truth.append(compose(truth[-1], Pose(d, 0.0, r)))
        noisy_d = d * (1 + odom_noise * 0.03 * rng.standard_normal())
        noisy_r = (
            r * (1 + odom_noise * 0.05 * rng.standard_normal())
            + odom_noise * 0.05 * d * rng.standard_normal()
        )
        odom.append(compose(odom[-1], Pose(noisy_d, 0.0, noisy_r)))
    angles = np.asarray(IR_SENSOR.beam_angles_rad)
    run = []
    for k, (true_pose, odom_pose) in enumerate(zip(truth, odom, strict=True)):
        ranges = room.cast(true_pose, angles, IR_SENSOR.max_range_m)
        ranges = ranges + 0.01 * rng.standard_normal(ranges.shape)
        run.append(Observation(t=0.5 * k, odom=odom_pose, ranges_m=ranges, truth=true_pose))
    return run


@pytest.fixture(scope="session")
def room() -> Room:
    return make_room()


@pytest.fixture(scope="session")
def room_run() -> list[Observation]:
    return make_run()


@pytest.fixture(scope="session")
def run_factory() -> Callable[..., list[Observation]]:
    return make_run


@pytest.fixture(scope="session")
def ir_sensor() -> SensorGeometry:
    return IR_SENSOR
