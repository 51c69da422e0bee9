"""Robot links for the session's tests: the simulator's link wrapped so that its commands
take time, can be stopped mid-move, lose the robot, or let it go, as a real EV3's link
does (import as ``tests.support.robot_links``)."""

from __future__ import annotations

import threading
import time
from typing import Any

from backend.links.base import LinkError
from backend.slam.observation import Observation


class RobotLike:
    """Wraps a link (the simulator's): moves and scans take ``move_s`` and ``scan_s`` of wall
    time, a ``stop`` cuts a move short, ``connected`` can be switched off (commands then
    fail as a dropped EV3 link's do), and ``close`` lets the robot go: a command waiting on
    it fails, as on a closed EV3 link. ``calls`` records (command, monotonic time)."""

    def __init__(self, inner: Any, move_s: float = 0.0, scan_s: float = 0.0) -> None:
        self.inner = inner
        self.move_s = move_s
        self.scan_s = scan_s
        self.connected = True
        self.last_error: str | None = None
        self.closed = False
        self.calls: list[tuple[str, float]] = []
        self.moving = threading.Event()  # set while a move or turn runs
        self.scanning = threading.Event()
        self._cut = threading.Event()  # a stop or a close came during the command
        self._lock = threading.Lock()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def count(self, command: str) -> int:
        with self._lock:
            return sum(1 for name, _ in self.calls if name == command)

    def _record(self, command: str) -> None:
        with self._lock:
            self.calls.append((command, time.monotonic()))

    def _check(self) -> None:
        if self.closed:
            raise LinkError("the EV3 link is closed")
        if not self.connected:
            raise LinkError(f"EV3 disconnected: {self.last_error or 'no link'}")

    def _take(self, seconds: float, flag: threading.Event) -> None:
        """Wait out a command; a stop or a close ends it early."""
        self._cut.clear()
        flag.set()
        try:
            self._cut.wait(seconds)
        finally:
            flag.clear()
        self._check()

    def scan(self) -> Observation:
        self._check()
        self._record("scan")
        self._take(self.scan_s, self.scanning)
        observation: Observation = self.inner.scan()
        return observation

    def move(self, distance_m: float) -> None:
        self._check()
        self._record("move")
        self._take(self.move_s, self.moving)
        self.inner.move(distance_m)

    def rotate(self, angle_rad: float) -> None:
        self._check()
        self._record("rotate")
        self._take(self.move_s, self.moving)
        self.inner.rotate(angle_rad)

    def stop(self) -> None:
        self._record("stop")
        if self.moving.is_set():
            self._cut.set()

    def drop(self, reason: str = "the agent closed the connection") -> None:
        """The link goes down, as an EV3's does when the agent goes away."""
        self.last_error = reason
        self.connected = False
        self._cut.set()

    def come_back(self) -> None:
        self.last_error = None
        self.connected = True

    def close(self) -> None:
        self._record("close")
        self.closed = True
        self.connected = False
        self._cut.set()


def wait_for(condition: Any, timeout_s: float = 5.0, what: str = "the condition") -> None:
    """Poll ``condition()`` (from a thread, not the event loop) until it is true."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)
