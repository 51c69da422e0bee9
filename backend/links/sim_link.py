"""The robot link to the virtual EV3: the same calls, and the same odometry, as the real robot.

The virtual EV3 only exposes what the hardware does (tacho counts, a scan, the
clock); odometry is integrated here from the encoders, exactly as the link to a
real EV3 does it, so the simulator exercises the same code path. Odometry starts
at (0, 0, 0) like a robot that has just been switched on; the true pose, in
world coordinates, comes with every observation. A link can also carry on after a
logged scan (a session rebuilt from its log after a restart): the robot stands where
that scan was taken, and its odometry and clock go on from what the scan recorded.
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
from backend.slam.pose import Pose


class SimLink(NoHardwareHealth):
    """A RobotLink over a VirtualEV3."""

    def __init__(
        self, ev3: VirtualEV3, *, odometry_start: Pose | None = None, clock_start_s: float = 0.0
    ) -> None:
        """``odometry_start`` and ``clock_start_s``: what the odometry and the clock read
        now (a link that carries on after a logged scan); a robot just switched on reads
        (0, 0, 0) and 0 s."""
        self.ev3 = ev3
        robot = ev3.robot
        self._odometry = WheelOdometry(
            robot.wheel_diameter_m,
            robot.axle_track_m,
            robot.encoder_counts_per_rev,
            **({} if odometry_start is None else {"start": odometry_start}),
        )
        self._odometry.update(*ev3.encoder_counts)
        self._clock_start_s = float(clock_start_s)  # the virtual EV3's clock starts at 0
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
        return self._clock_start_s + self.ev3.time_s

    def scan(self) -> Observation:
        t = self.robot_time_s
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


def open_sim_link(
    world: World, *, sensor_kind: str = "ir", seed: int = 0, after: Observation | None = None
) -> SimLink:
    """A link to a virtual EV3 with the default robot, standing at the world's start pose.

    ``after``: a scan logged in this world (with its true pose) to carry on from: the robot
    stands where it was taken, its odometry reads what the scan recorded, and its clock
    what it read once that scan was done. What the robot did after it (the moves the log
    had not recorded yet) is lost; ``seed`` starts the noise afresh.
    """
    sensor = make_sensor(sensor_kind)
    if after is None:
        return SimLink(VirtualEV3(world, sensor=sensor, seed=seed))
    if after.truth is None:
        raise ValueError("the scan has no true pose: only a simulator's scan can be carried on")
    ev3 = VirtualEV3(world, sensor=sensor, seed=seed, start=Pose(*after.truth))
    clock_s = float(after.t) + sensor.scan_duration_s
    return SimLink(ev3, odometry_start=Pose(*after.odom), clock_start_s=clock_s)
