"""Who may use the service: a token, the host names it answers to, and same-origin writes.

The service moves a real robot, so the web API is guarded as Jupyter guards its
notebooks (docs/security.md):

* **Token.** Every route under ``/api`` but ``/api/health``, and every WebSocket, needs
  the token: in the ``ev3slam_token`` cookie or an ``Authorization: Bearer`` header.
  Opening any page with ``?token=…`` swaps it for that cookie (HttpOnly, SameSite=Strict)
  and redirects to the same page without it, so the token leaves the address bar. The
  dashboard's own files need no token: the page shows how to sign in when the API says 401.
* **Host.** Only the names the server was bound to, loopback names and the ones allowed
  by hand are answered (421 otherwise): a page on ``attacker.example`` that rebinds its
  name to 127.0.0.1 reaches nothing (DNS rebinding).
* **Origin.** A WebSocket, or a request that changes state (anything but GET, HEAD and
  OPTIONS), whose ``Origin`` is not the server's own is refused (403): another site's page
  cannot drive the robot through a browser that holds the cookie (CSRF).

The guard is plain ASGI middleware, so it covers HTTP and WebSocket alike.
"""

from __future__ import annotations

import base64
import hmac
import ipaddress
import os
from collections.abc import Awaitable, Callable, Iterable, MutableMapping
from dataclasses import dataclass, field
from http import cookies
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from starlette.responses import JSONResponse, RedirectResponse, Response

TOKEN_COOKIE = "ev3slam_token"
TOKEN_FILE = "token"  # in the data directory, mode 0600
MIN_TOKEN_CHARS = 16
OPEN_PATHS = frozenset({"/api/health"})
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
# A WebSocket refused before it is accepted: the handshake fails with HTTP 403; the code
# is what an accepted one would be closed with (1008: policy violation).
WEBSOCKET_POLICY_VIOLATION = 1008

Scope = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[MutableMapping[str, Any]]]
Send = Callable[[MutableMapping[str, Any]], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

SIGN_IN_HINT = (
    "sign in: open the dashboard with the link the server printed when it started "
    "(http://…/?token=…), or send the header 'Authorization: Bearer <token>'; the token is "
    "in the file 'token' of the server's data directory"
)


def new_token() -> str:
    """A random token: 24 bytes, URL-safe (32 characters)."""
    return base64.urlsafe_b64encode(os.urandom(24)).decode("ascii")


def load_or_create_token(data_dir: Path) -> str:
    """The token kept in the data directory, made on first start (mode 0600, like an SSH key)."""
    path = data_dir / TOKEN_FILE
    if path.is_file():
        token = path.read_text(encoding="utf-8").strip()
        check_token(token, f"the token in {path}")
        return token
    data_dir.mkdir(parents=True, exist_ok=True)
    token = new_token()
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w", encoding="utf-8") as file:
        file.write(token + "\n")
    return token


def check_token(token: str, what: str = "the token") -> None:
    """ValueError unless the token is long enough to resist guessing and fits in a header."""
    if len(token) < MIN_TOKEN_CHARS or not token.isprintable() or " " in token:
        raise ValueError(
            f"{what} must be at least {MIN_TOKEN_CHARS} printable characters without spaces; "
            "leave it out and the server makes one"
        )


def is_loopback(host: str) -> bool:
    """Whether a bind address or host name stays on this machine."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class AccessPolicy:
    """What the guard lets in. ``token`` None: no token needed (loopback binds only, see
    the serve command); ``hosts``: the host names answered besides the loopback ones."""

    token: str | None = None
    hosts: frozenset[str] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        if self.token is not None:
            check_token(self.token)

    @classmethod
    def for_bind(
        cls, bind_host: str, token: str | None, allowed_hosts: Iterable[str] = ()
    ) -> AccessPolicy:
        """The policy of a server bound to ``bind_host``: that name, loopback names and the
        allowed ones. A wildcard bind (0.0.0.0, ::) answers to no name by itself: the
        machine's names must be allowed by hand."""
        names = {name.lower() for name in allowed_hosts}
        if bind_host not in ("0.0.0.0", "::", ""):
            names.add(bind_host.lower())
        return cls(token=token, hosts=frozenset(names))

    def host_allowed(self, host_header: str) -> bool:
        name = _host_name(host_header)
        return name in LOOPBACK_NAMES or name in self.hosts or is_loopback(name)

    def token_matches(self, presented: str | None) -> bool:
        if self.token is None:
            return True
        if presented is None:
            return False
        return hmac.compare_digest(presented.encode("utf-8"), self.token.encode("utf-8"))


class AccessGuard:
    """ASGI middleware enforcing an :class:`AccessPolicy` on HTTP and WebSocket scopes."""

    def __init__(self, app: ASGIApp, policy: AccessPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        host = headers.get("host", "")
        path: str = scope.get("path", "")
        if not self.policy.host_allowed(host):
            detail = (
                f"this server does not answer to the host name {_host_name(host)!r}; "
                "start it with --allowed-host NAME to add one"
            )
            await _refuse(scope, receive, send, 421, detail)
            return
        origin = headers.get("origin")
        writes = kind == "websocket" or scope.get("method", "GET") not in SAFE_METHODS
        if writes and origin is not None and not _same_origin(origin, host):
            detail = f"requests from the page of another site ({origin}) may not use this server"
            await _refuse(scope, receive, send, 403, detail)
            return
        query_token = _query_token(scope)
        if kind == "http" and query_token is not None:
            await self._sign_in(scope, send, query_token, path)
            return
        guarded = kind == "websocket" or (path.startswith("/api/") and path not in OPEN_PATHS)
        if guarded and not self.policy.token_matches(_presented_token(headers)):
            await _refuse(scope, receive, send, 401, SIGN_IN_HINT)
            return
        await self.app(scope, receive, send)

    async def _sign_in(self, scope: Scope, send: Send, token: str, path: str) -> None:
        """``?token=…``: set the cookie if it is right, and send the page again without it."""
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"))
        kept = [(k, v) for k, v in query if k != "token"]
        response: Response
        if self.policy.token is not None and not self.policy.token_matches(token):
            detail = "the token in the link is not this server's; " + SIGN_IN_HINT
            response = JSONResponse({"detail": detail}, status_code=401)
        else:
            response = RedirectResponse(path + (f"?{urlencode(kept)}" if kept else ""), 303)
            if self.policy.token is not None:
                response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
        await response(scope, _no_body, send)


def _headers(scope: Scope) -> dict[str, str]:
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}


def _host_name(host_header: str) -> str:
    """The name of a Host header without its port: ``[::1]:8000`` → ``::1``."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def _same_origin(origin: str, host_header: str) -> bool:
    """Whether an Origin header names this server: its host and port are the Host header's."""
    parts = urlsplit(origin)
    return parts.scheme in ("http", "https") and parts.netloc.lower() == host_header.lower()


def _query_token(scope: Scope) -> str | None:
    for key, value in parse_qsl(scope.get("query_string", b"").decode("latin-1")):
        if key == "token":
            return value
    return None


def _presented_token(headers: dict[str, str]) -> str | None:
    authorization = headers.get("authorization", "")
    if authorization[:7].lower() == "bearer ":
        return authorization[7:].strip()
    jar = cookies.SimpleCookie()
    try:
        jar.load(headers.get("cookie", ""))
    except cookies.CookieError:
        return None
    morsel = jar.get(TOKEN_COOKIE)
    return morsel.value if morsel is not None else None


async def _refuse(scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
    if scope["type"] == "websocket":
        await receive()  # the connect event
        reason = detail[:120]  # a close frame's reason holds at most 123 bytes
        await send(
            {"type": "websocket.close", "code": WEBSOCKET_POLICY_VIOLATION, "reason": reason}
        )
        return
    await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send)


async def _no_body() -> MutableMapping[str, Any]:
    """A receive channel for answers that never read the request."""
    return {"type": "http.request", "body": b"", "more_body": False}
