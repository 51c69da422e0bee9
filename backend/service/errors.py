"""Requests the service refuses, each with the HTTP status that fits and a sentence for the user.

The routes do not catch them: one exception handler in ``app.py`` answers
``{"detail": ...}`` with the status, and the WebSocket sends them as error frames.
"""

from __future__ import annotations


class ServiceError(RuntimeError):
    """A request the service refuses; ``status`` is the HTTP status, ``detail`` what to do."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail


class ControlError(ServiceError):
    """A control that does not fit the session's state (409) or is malformed (422)."""
