"""A robot link that plays back a recorded log: the same interface as the simulator and the EV3.

``scan()`` returns the next logged observation; moves and turns are ignored
(the log already contains where the robot went). When the log is exhausted
``scan()`` raises LinkError, which ends a replay session.
"""

from __future__ import annotations

from backend.links.base import LinkError, NoHardwareHealth
from backend.logs.base import RecordedLog
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation


class ReplayLink(NoHardwareHealth):
    """A RobotLink over a RecordedLog; running out of steps is an error of ``scan``."""

    def __init__(self, log: RecordedLog) -> None:
        self._log = log
        self._robot = log.header.robot if log.header.robot is not None else RobotGeometry()
        self.steps_read = 0
        self._last_t_s: float | None = None

    @property
    def sensor(self) -> SensorGeometry:
        return self._log.header.sensor

    @property
    def robot(self) -> RobotGeometry:
        return self._robot

    @property
    def bumps(self) -> int:
        """A log does not say which moves ended at a wall."""
        return 0

    @property
    def robot_time_s(self) -> float | None:
        """The time of the last replayed observation; None before the first."""
        return self._last_t_s

    def scan(self) -> Observation:
        """The next logged step; LogFormatError passes through with its line number."""
        try:
            observation = next(self._log.steps)
        except StopIteration:
            raise LinkError(f"the log has no more steps (it had {self.steps_read})") from None
        self.steps_read += 1
        self._last_t_s = observation.t
        return observation

    def move(self, distance_m: float) -> None:
        """A replay cannot drive: the log decides where the robot goes."""

    def rotate(self, angle_rad: float) -> None:
        """A replay cannot turn: the log decides where the robot goes."""

    def stop(self) -> None:
        """Nothing moves."""

    def close(self) -> None:
        """Stop reading; the log's file is closed when its iterator is released."""
        close = getattr(self._log.steps, "close", None)
        if close is not None:
            close()
