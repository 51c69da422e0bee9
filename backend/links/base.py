"""The robot link: the one small interface every source of observations speaks.

The simulator, the real EV3 and log replay implement it, so policies,
sessions and the dashboard never know which one they drive. Calls block until
the robot has done what was asked; the service runs them off its event loop.
"""

from __future__ import annotations

from typing import Any, Protocol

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

    # --- health: what the session shows, and how it paces a run ---------------------

    @property
    def connected(self) -> bool:
        """Whether the robot can be reached right now (always True for the simulator and a
        replay; an EV3 link is False while it reconnects)."""
        ...

    @property
    def last_error(self) -> str | None:
        """Why the link last went down or a command failed; None while all is well."""
        ...

    @property
    def bumps(self) -> int:
        """Moves that ended at a wall so far (0 where the robot cannot tell)."""
        ...

    @property
    def robot_time_s(self) -> float | None:
        """The robot's own clock (s) after the last call: the virtual EV3's time, or the time
        of the last replayed observation. None for a real robot, which keeps wall-clock time
        by itself (nothing for the session to pace)."""
        ...

    def robot_report(self) -> dict[str, Any] | None:
        """What a physical robot says of itself (address, battery, devices, reconnects), for
        ``GET /api/sessions/{id}/robot``; None when there is no physical robot."""
        ...

    # --- commands ----------------------------------------------------------------------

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
        """Stop the motors now. May be called from another thread while a command runs: a
        real robot cuts that command short (it returns), the simulator has nothing to stop."""
        ...

    def close(self) -> None:
        """Release the robot for good (motors stopped, nothing reconnects); the link is
        unusable afterwards, and a command waiting on it raises LinkError."""
        ...


class NoHardwareHealth:
    """The health of a link with no physical robot to lose (the simulator, a replay): always
    connected, never an error, nothing to report."""

    @property
    def connected(self) -> bool:
        return True

    @property
    def last_error(self) -> str | None:
        return None

    def robot_report(self) -> dict[str, Any] | None:
        return None
