"""The robot link: the one small interface every source of observations speaks.

The simulator, the real EV3 and log replay implement it, so policies,
sessions and the dashboard never know which one they drive. Calls block until
the robot has done what was asked; the service runs them off its event loop.
"""

from __future__ import annotations

from typing import Protocol

from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation


class LinkError(RuntimeError):
    """The robot could not do what was asked (disconnected, replay exhausted, ...)."""


class RobotLink(Protocol):
    """Commands in (move, rotate, stop, scan); observations out."""

    @property
    def sensor(self) -> SensorGeometry: ...

    @property
    def robot(self) -> RobotGeometry: ...

    def scan(self) -> Observation:
        """Take a full scan where the robot stands; return it with odometry, time and (sim) truth."""
        ...

    def move(self, distance_m: float) -> None:
        """Drive straight by ``distance_m`` (negative: backwards); stops early at a wall."""
        ...

    def rotate(self, angle_rad: float) -> None:
        """Turn on the spot by ``angle_rad``, counter-clockwise positive."""
        ...

    def stop(self) -> None:
        """Stop the motors now."""
        ...

    def close(self) -> None:
        """Release the robot; the link is unusable afterwards."""
        ...
