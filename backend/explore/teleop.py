"""Teleoperation in steps, like the student project's W/A/S/D simulator: each key is one move or
turn, and a new key replaces the one waiting instead of queueing behind it."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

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
    """Plays the user's commands, one per scan.

    A script of keys given at the start (recording from the command line) plays in turn.
    A live command (:meth:`push`) replaces whatever waits instead of queueing behind it:
    on a real robot a command takes seconds (its move, then the scan after it), so eight
    quick presses must not book forty seconds of driving. At most one command waits; the
    one being played finishes first (each is one short step, and the scan after it is what
    the map needs), then only the latest one waiting plays. A key held down, which the
    dashboard repeats, therefore keeps exactly one command waiting, and the robot drives
    on for one step after it is let go unless ``stop`` (:meth:`clear`) drops that one.

    With ``finish_when_idle`` (recording from a script of keys) the run ends when
    nothing is left to play; otherwise the policy waits, scanning in place.

    ``push``, ``clear`` and ``halt`` may come from another thread than ``decide`` (the
    service's event loop, while a step runs in a worker). ``clock`` is time.monotonic,
    replaceable for tests.
    """

    needs_map = False  # the user drives

    def __init__(
        self,
        commands: Iterable[str] = (),
        *,
        finish_when_idle: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._lock = threading.Lock()
        self._queue: deque[str] = deque(command_for_key(c) for c in commands)
        self._finish_when_idle = finish_when_idle
        self._clock = clock
        self._playing: str | None = None  # played by the last decide, its scan not yet in
        self._playing_since = 0.0
        self.last_busy_s: float | None = None  # how long the last command kept the robot busy

    def push(self, command_or_key: str) -> None:
        """Play this command next, instead of any command waiting (ValueError if unknown)."""
        name = command_for_key(command_or_key)
        with self._lock:
            self._queue.clear()
            self._queue.append(name)

    def clear(self) -> None:
        """Drop every command waiting (the ``stop`` command; braking is the link's)."""
        with self._lock:
            self._queue.clear()

    def halt(self) -> None:
        """The robot no longer plays a command: the run paused, stopped or lost the robot
        before the scan after the command came in."""
        with self._lock:
            self._playing = None

    @property
    def pending(self) -> int:
        """How many commands wait (at most one, but for a script's)."""
        return len(self._queue)

    def report(self) -> dict[str, Any]:
        """What the driver needs to know: ``pending``, the command that plays next (or None);
        ``playing``, the one the robot is busy with, its move and the scan after it (or
        None); ``busy_s``, for how long it has been so far (0 when idle); ``last_s``, how
        long the last command took, move and scan (None before the first)."""
        with self._lock:
            playing = self._playing
            busy_s = self._clock() - self._playing_since if playing is not None else 0.0
            return {
                "pending": self._queue[0] if self._queue else None,
                "playing": playing,
                "busy_s": round(max(busy_s, 0.0), 2),
                "last_s": round(self.last_busy_s, 2) if self.last_busy_s is not None else None,
            }

    def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
        """The scan after the command played last is in: that one is done; play the next."""
        with self._lock:
            now = self._clock()
            if self._playing is not None:
                self.last_busy_s = now - self._playing_since
            self._playing = None
            if not self._queue:
                return None if self._finish_when_idle else []
            self._playing = self._queue.popleft()
            self._playing_since = now
            return [COMMANDS[self._playing]]
