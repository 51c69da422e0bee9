"""What every log reader returns: the sensor it was recorded with and its steps, in order."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.pose import Pose


class LogFormatError(ValueError):
    """A log line that cannot be read; the message names the file and the line number."""

    def __init__(self, path: str | Path, line_number: int, problem: str) -> None:
        self.path = str(path)
        self.line_number = line_number
        self.problem = problem
        super().__init__(f"{self.path}, line {line_number}: {problem}")


START_KEY = "start"
"""The header's ``start: [x, y, theta]``: the robot's first pose in the world, where known."""


@dataclass(frozen=True)
class LogHeader:
    """The facts of a whole run: sensor geometry, robot geometry (if known) and free metadata."""

    sensor: SensorGeometry
    robot: RobotGeometry | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def start_pose(self) -> Pose | None:
        """Where the run's first pose lies in the world (a simulator log recorded in a world
        says so): SLAM then maps in the world frame. None: the map frame starts at the first
        pose, (0, 0, 0) (docs/formats.md)."""
        value = self.meta.get(START_KEY)  # checked by the reader (jsonl.parse_header)
        return None if value is None else Pose(*(float(v) for v in value))


@dataclass
class RecordedLog:
    """A log opened for reading. Steps are produced lazily, so a malformed line deep in a
    large log raises LogFormatError only when the reader reaches it."""

    header: LogHeader
    steps: Iterator[Observation]
