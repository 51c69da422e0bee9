"""A session's snapshots, written off the step path: read under the engine's lock, saved outside it.

Reading the run (the map, the stats) must not interleave with a step, but encoding
and writing the files (PNG, zip, the quadtree: tens of MB on a large map) need only
what was read. So a snapshot is a :class:`Capture` taken under the session's lock,
then saved while the robot may already go on. Saves are written one at a time and
in the order they were taken, so an older snapshot never lands over a newer one,
and no two snapshots mix their files.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from backend.service.session_state import FinishReason, SessionState
from backend.slam.grid_map import OccupancyGrid


@dataclass(frozen=True)
class Capture:
    """What one snapshot saves, as the run was when it was read."""

    state: SessionState  # the state the files describe
    error: str | None
    finish_reason: FinishReason | None
    steps: int
    stats: dict[str, Any]  # JSON-safe
    grid: OccupancyGrid | None  # None before the first step: there is no map yet
    final: bool  # the map rebuilt along the best path (with the quadtree), not the live one


class SnapshotJobs:
    """The order of one session's snapshots, and the jobs not done yet."""

    def __init__(self) -> None:
        # Held from the moment a snapshot is read until its files are in place.
        self._saving = threading.Lock()
        self._idle = threading.Condition()
        self._pending = 0  # jobs begun and not ended (queued for a worker, or running)
        self.closed = False  # the session is closing: jobs not started yet do nothing

    @property
    def saving(self) -> bool:
        """Whether a snapshot is being read or saved right now."""
        return self._saving.locked()

    def begin(self) -> None:
        """Count a job that will run later (call before handing it to a worker)."""
        with self._idle:
            self._pending += 1

    def end(self) -> None:
        with self._idle:
            self._pending -= 1
            self._idle.notify_all()

    def wait_idle(self, timeout_s: float | None = None) -> bool:
        """Block until every job begun has ended (or ``timeout_s`` has passed: False)."""
        with self._idle:
            return self._idle.wait_for(lambda: self._pending == 0, timeout=timeout_s)

    def run(
        self,
        read: Callable[[], Capture],
        save: Callable[[Capture], float],
        *,
        taken: Callable[[], None] = lambda: None,
        wait: bool = True,
    ) -> float | None:
        """Read the run, call ``taken`` (the run may step again), then save; the time saved,
        or None when nothing was saved. ``read`` takes the engine's lock itself.

        ``wait=False`` gives up at once when another snapshot is still being saved (a
        periodic snapshot: the next one is due soon anyway); ``wait=True`` waits for it."""
        try:
            if self.closed or not self._saving.acquire(blocking=wait):
                return None
            try:
                capture = read()
            except BaseException:
                self._saving.release()
                raise
        finally:
            taken()
        try:
            return save(capture)
        finally:
            self._saving.release()
