"""Request bodies counted while they arrive: a client cannot make the server read or spool
more than a route accepts, whether it sends a Content-Length or streams chunks.

A declared length over the limit is answered 413 before a byte of the body is read; a
body without one (chunked) is counted as it comes, and the moment it passes the limit
the request fails with the same 413. The upload routes spool their files to anonymous
temporary files, which vanish with the request, so nothing is left on disk.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Mapping, MutableMapping
from dataclasses import dataclass
from typing import Any

from fastapi import HTTPException
from fastapi.responses import JSONResponse

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

MULTIPART_SLACK_BYTES = 64 * 1024  # form field names, boundaries and small fields
DEFAULT_BODY_BYTES = 64 * 1024  # JSON requests: a session's settings, a control


@dataclass(frozen=True)
class BodyLimit:
    """The most a route's body may hold, and what to do about a larger one."""

    max_bytes: int
    advice: str


class BodyTooLarge(HTTPException):
    """Raised from the request's receive channel; an HTTPException, so that FastAPI passes
    it through its body parsing to the 413 answer."""

    def __init__(self, limit: BodyLimit, declared_bytes: int | None = None) -> None:
        size = (
            f"the upload is {declared_bytes / (1024 * 1024):.1f} MB"
            if declared_bytes is not None
            else "the upload goes on"
        )
        super().__init__(
            413,
            f"{size}; the limit is {_megabytes(limit.max_bytes)} — {limit.advice}",
        )


class BodyLimits:
    """ASGI middleware: ``limits`` by path for uploads, ``DEFAULT_BODY_BYTES`` elsewhere."""

    def __init__(self, app: ASGIApp, limits: Mapping[str, BodyLimit]) -> None:
        self.app = app
        self.limits = dict(limits)
        self.default = BodyLimit(DEFAULT_BODY_BYTES, "requests to this route are small JSON")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        limit = self.limits.get(scope.get("path", ""), self.default)
        allowed = limit.max_bytes + MULTIPART_SLACK_BYTES
        declared = _content_length(scope)
        if declared is not None and declared > allowed:
            refusal = BodyTooLarge(limit, declared)
            await JSONResponse({"detail": refusal.detail}, status_code=413)(scope, receive, send)
            return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > allowed:
                    raise BodyTooLarge(limit)
            return message

        await self.app(scope, counted, send)


def _content_length(scope: Scope) -> int | None:
    for key, value in scope.get("headers", []):
        if key.lower() == b"content-length":
            text = value.decode("latin-1").strip()
            return int(text) if text.isdigit() else None
    return None


def _megabytes(size_bytes: int) -> str:
    if size_bytes >= 1024 * 1024:
        return f"{size_bytes / (1024 * 1024):.0f} MB"
    return f"{size_bytes / 1024:.0f} KB"
