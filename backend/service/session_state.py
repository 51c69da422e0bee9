"""The states of a session and which controls may leave them.

A ``str`` enum, so the REST answers, the WebSocket frames and the SQLite rows hold the
same plain strings (``"running"``) as the values here.

    created ──start──> running ──pause──> paused ──start──> running
       │                  │                  │
       └─step─> paused    └─(by itself)──> finished | disconnected | failed

Every active state (created, running, paused, disconnected) can stop (-> finished); a
step or a run ends by itself at the step limit, when the policy is done, when a replay
runs out (finished), when the robot goes away (disconnected: it can be started again)
or on an error (failed). Reset takes any state back to created.

A finished session says why it finished (:class:`FinishReason`); a session that paused by
itself says why in its error line (:func:`idle_pause_note`, or the full disk's note).
"""

from __future__ import annotations

from enum import StrEnum


class SessionState(StrEnum):
    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    FINISHED = "finished"
    DISCONNECTED = "disconnected"
    FAILED = "failed"

    @property
    def active(self) -> bool:
        """A run can go on from here; finished and failed sessions only reset."""
        return self not in (SessionState.FINISHED, SessionState.FAILED)

    @property
    def can_start(self) -> bool:
        """``start`` and ``step`` may leave this state: every active one but running."""
        return self.active and self is not SessionState.RUNNING


class FinishReason(StrEnum):
    """Why a session finished; the REST record, its stats and the frames say it beside the state."""

    EXPLORED = "explored"  # the policy is done (exploring: no reachable frontier is left)
    STEP_LIMIT = "step limit"  # it took max_steps scans
    STOPPED = "stopped"  # the user stopped it
    LOG_ENDED = "end of log"  # a replay played its whole log


# What older versions stored for a reason that has another name now (read by ``storage``).
RENAMED_FINISH_REASONS = {"log ended": FinishReason.LOG_ENDED}


def finish_reason_of(value: str) -> FinishReason:
    """The finish reason a stored string names, under its old name too; ValueError otherwise."""
    renamed = RENAMED_FINISH_REASONS.get(value)
    return renamed if renamed is not None else FinishReason(value)


def idle_pause_note(idle_pause_s: float) -> str:
    """Why a running session that nobody watched for ``idle_pause_s`` paused by itself."""
    minutes = idle_pause_s >= 60
    duration = f"{idle_pause_s / 60:.3g} min" if minutes else f"{idle_pause_s:.3g} s"
    return f"paused: nobody watched it for {duration}"
