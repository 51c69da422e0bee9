"""Teleoperation in steps, like the student project's W/A/S/D simulator: each key is one move or turn."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from backend.explore.actions import Action, Move, Rotate
from backend.explore.slam_view import SlamView
from backend.slam.observation import Observation

STEP_M = 0.05
TURN_RAD = math.radians(15.0)

COMMANDS: dict[str, Action] = {
    "forward": Move(STEP_M),
    "back": Move(-STEP_M),
    "left": Rotate(TURN_RAD),
    "right": Rotate(-TURN_RAD),
}

KEYS = {
    "w": "forward",
    "s": "back",
    "a": "left",
    "d": "right",
    "arrowup": "forward",
    "arrowdown": "back",
    "arrowleft": "left",
    "arrowright": "right",
}


def command_for_key(key: str) -> str:
    """Map a key name (``w``, ``ArrowUp``, ...) or a command name to a command; ValueError if unknown."""
    name = key.strip().lower()
    if name in COMMANDS:
        return name
    if name in KEYS:
        return KEYS[name]
    raise ValueError(
        f"unknown teleop command {key!r}; use one of {', '.join(COMMANDS)} or the keys W/A/S/D"
    )


class TeleopPolicy:
    """Plays queued commands one per scan.

    With ``finish_when_idle`` (recording from a script of keys) the run ends when
    the queue is empty; otherwise the policy waits, scanning in place.
    """

    needs_map = False  # the user drives

    def __init__(self, commands: Iterable[str] = (), *, finish_when_idle: bool = False) -> None:
        self._queue: deque[str] = deque(command_for_key(c) for c in commands)
        self._finish_when_idle = finish_when_idle

    def push(self, command_or_key: str) -> None:
        self._queue.append(command_for_key(command_or_key))

    @property
    def pending(self) -> int:
        return len(self._queue)

    def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
        if not self._queue:
            return None if self._finish_when_idle else []
        return [COMMANDS[self._queue.popleft()]]
