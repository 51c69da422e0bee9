"""The robot link to the virtual EV3: the same calls, and the same odometry, as the real robot.

The virtual EV3 only exposes what the hardware does (tacho counts, a scan, the
clock); odometry is integrated here from the encoders, exactly as the link to a
real EV3 does it, so the simulator exercises the same code path. Odometry starts
at (0, 0, 0) like a robot that has just been switched on; the true pose, in
world coordinates, comes with every observation.
"""

from __future__ import annotations

import numpy as np

from backend.links.base import NoHardwareHealth
from backend.sim.ev3 import VirtualEV3
from backend.sim.sensors import make_sensor
from backend.sim.world import World
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.odometry import WheelOdometry


class SimLink(NoHardwareHealth):
    """A RobotLink over a VirtualEV3."""

    def __init__(self, ev3: VirtualEV3) -> None:
        self.ev3 = ev3
        robot = ev3.robot
        self._odometry = WheelOdometry(
            robot.wheel_diameter_m, robot.axle_track_m, robot.encoder_counts_per_rev
        )
        self._odometry.update(*ev3.encoder_counts)
        self.bumps = 0  # moves that ended at a wall: policies should keep this low

    @property
    def sensor(self) -> SensorGeometry:
        return self.ev3.sensor.geometry

    @property
    def robot(self) -> RobotGeometry:
        return self.ev3.robot

    @property
    def robot_time_s(self) -> float:
        """The virtual EV3's clock, which moves only as fast as its commands take."""
        return self.ev3.time_s

    def scan(self) -> Observation:
        t = self.ev3.time_s
        ranges = np.asarray(self.ev3.scan(), dtype=np.float64)
        return Observation(
            t=t,
            odom=self._odometry.pose,
            ranges_m=ranges,
            truth=self.ev3.true_pose,
        )

    def move(self, distance_m: float) -> None:
        self._after_command(self.ev3.move(distance_m))

    def rotate(self, angle_rad: float) -> None:
        self._after_command(self.ev3.rotate(angle_rad))

    def _after_command(self, bumped: bool) -> None:
        # Integrate after every command: a move and a turn read together would be taken
        # for one arc. The real EV3 link does the same with its stream of encoder readings.
        self._odometry.update(*self.ev3.encoder_counts)
        if bumped:
            self.bumps += 1

    def stop(self) -> None:
        """The virtual robot only moves inside move/rotate, so there is nothing to stop."""

    def close(self) -> None:
        """Nothing to release."""


def open_sim_link(world: World, *, sensor_kind: str = "ir", seed: int = 0) -> SimLink:
    """A link to a virtual EV3 with the default robot, standing at the world's start pose."""
    return SimLink(VirtualEV3(world, sensor=make_sensor(sensor_kind), seed=seed))
