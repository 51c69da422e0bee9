"""What every log reader returns: the sensor it was recorded with and its steps, in order."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation


class LogFormatError(ValueError):
    """A log line that cannot be read; the message names the file and the line number."""

    def __init__(self, path: str | Path, line_number: int, problem: str) -> None:
        self.path = str(path)
        self.line_number = line_number
        self.problem = problem
        super().__init__(f"{self.path}, line {line_number}: {problem}")


@dataclass(frozen=True)
class LogHeader:
    """The facts of a whole run: sensor geometry, robot geometry (if known) and free metadata."""

    sensor: SensorGeometry
    robot: RobotGeometry | None = None
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class RecordedLog:
    """A log opened for reading. Steps are produced lazily, so a malformed line deep in a
    large log raises LogFormatError only when the reader reaches it."""

    header: LogHeader
    steps: Iterator[Observation]
