"""The reliable line to an EV3 agent over TCP: handshake, sequence numbers, reconnects (docs/ev3_protocol.md).

The channel carries messages and knows nothing of what they mean; EV3Link
(backend/links/ev3_link.py) turns them into odometry, ranges and status.

A dropped connection is retried in the background with exponential backoff;
meanwhile ``connected`` is False and requests wait up to ``reconnect_timeout_s``
and then raise LinkError, so a session can pause and say so. Sequence numbers
make the drop harmless: every command carries a ``seq`` the agent de-duplicates,
every telemetry message an ``aseq``; after a reconnect the agent replays what
we missed, we skip what we already saw, and resend only the commands the agent
never received. A reply is thus neither lost nor delivered twice. Pings keep
the agent's dead-man satisfied and tell a silent, half-open connection from a
quiet one.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from backend.links.base import LinkError

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
"""The agent protocol version this channel speaks (ev3_agent/agent_protocol.py)."""
DEFAULT_AGENT_PORT = 8765
"""The TCP port ev3_agent.py listens on unless told otherwise (ev3_agent/agent_config.py)."""

Context = TypeVar("Context")
"""What the receiver of the messages notes beside a command's reply (EV3Link: the odometry)."""


class AuthenticationError(LinkError):
    """The agent refused us (wrong token, other protocol version, busy): retrying will not help."""


@dataclass(frozen=True)
class ChannelTiming:
    """How long the channel waits for the agent, and how often it checks on it (seconds)."""

    connect_timeout_s: float = 5.0  # the first connection, and each TCP connect
    reconnect_timeout_s: float = 10.0  # a request waits this long for a dropped line to return
    command_timeout_s: float = 60.0  # a command's terminal reply
    ping_interval_s: float = 0.25
    liveness_timeout_s: float = 2.0  # silence after which the line counts as dropped
    backoff_initial_s: float = 0.05  # reconnect attempts, doubling up to backoff_max_s
    backoff_max_s: float = 2.0


class AgentChannel(Generic[Context]):
    """Commands out, each answered by one terminal reply; telemetry in, every message once.

    ``on_welcome(welcome, new_agent)`` is called on every connect, ``new_agent`` True the
    first time and after the agent restarted (its counters started again).
    ``on_message(message)`` is called for every message from the agent, in order, each once
    across reconnects; what it returns for the terminal reply of a command comes back from
    :meth:`request` beside that reply, taken at the very moment the reply arrived. Both run
    on the channel's threads under its lock: they must be quick and must not call back in.
    ``on_connection_change(connected, reason)`` is called from a background thread whenever
    the line goes down or comes back.
    """

    def __init__(
        self,
        host: str,
        port: int,
        token: str,
        *,
        on_welcome: Callable[[dict[str, Any], bool], None],
        on_message: Callable[[dict[str, Any]], Context],
        on_connection_change: Callable[[bool, str | None], None] | None = None,
        client_id: str | None = None,
        timing: ChannelTiming = ChannelTiming(),
    ) -> None:
        """Does not connect yet: :meth:`connect` does."""
        self.on_welcome = on_welcome
        self.on_message = on_message
        self.on_connection_change = on_connection_change
        self.host, self.port = host, int(port)
        self._token = token
        self.client_id = client_id or uuid.uuid4().hex
        self.timing = timing

        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._connected = False
        self._closed = False
        self._reconnecting = False
        self._agent_id: str | None = None
        self._last_aseq = 0
        self._last_rx_s = time.monotonic()
        self._next_seq = 1
        self._pending: dict[int, dict[str, Any]] = {}  # seq -> command not yet answered
        self._results: dict[int, tuple[dict[str, Any], Context]] = {}  # seq -> terminal reply
        self.welcome: dict[str, Any] = {}
        self.last_error: str | None = None  # why the line is down, for the dashboard
        self.telemetry_gaps = 0  # aseq numbers the agent could no longer replay
        self.reconnect_count = 0

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def closed(self) -> bool:
        return self._closed

    def connect(self) -> None:
        """Connect now (LinkError if the agent cannot be reached within connect_timeout_s),
        then keep the line alive with pings until :meth:`close`."""
        self._connect_with_retries(self.timing.connect_timeout_s)
        pinger = threading.Thread(target=self._ping_loop, name="ev3-ping", daemon=True)
        pinger.start()

    def close(self) -> None:
        """Hang up; requests waiting for a reply raise LinkError."""
        with self._cond:
            self._closed = True
            sock, self._sock = self._sock, None
            self._connected = False
            self._cond.notify_all()
        if sock is not None:
            _close_socket(sock)

    # --- commands ------------------------------------------------------------------------

    def request(
        self,
        command: dict[str, Any],
        *,
        timeout_s: float | None = None,
        reconnect_timeout_s: float | None = None,
    ) -> tuple[dict[str, Any], Context]:
        """Send a command and wait for its terminal reply, across reconnects.

        Returns the reply and what ``on_message`` returned for it.
        """
        timeout_s = self.timing.command_timeout_s if timeout_s is None else timeout_s
        wait_down_s = (
            self.timing.reconnect_timeout_s if reconnect_timeout_s is None else reconnect_timeout_s
        )
        with self._cond:
            if self._closed:
                raise LinkError("the EV3 link is closed")
            seq = self._next_seq
            self._next_seq += 1
            message = dict(command, seq=seq)
            self._pending[seq] = message
        try:
            self._send(message)  # if the line is down, the reconnect resends it
            deadline = time.monotonic() + timeout_s
            down_since: float | None = None
            with self._cond:
                while seq not in self._results:
                    if self._closed:
                        raise LinkError("the EV3 link is closed")
                    now = time.monotonic()
                    if self._connected:
                        down_since = None
                    else:
                        down_since = now if down_since is None else down_since
                        if now - down_since >= wait_down_s:
                            raise LinkError(f"EV3 disconnected: {self.last_error or 'no link'}")
                    if now >= deadline:
                        raise LinkError(f"EV3 {command['type']} timed out after {timeout_s:.1f} s")
                    self._cond.wait(0.05)
                return self._results.pop(seq)
        finally:
            with self._cond:
                self._pending.pop(seq, None)
                self._results.pop(seq, None)

    def _send(self, message: dict[str, Any]) -> None:
        sock = self._sock
        if sock is None:
            return
        line = (json.dumps(message, separators=(",", ":"), allow_nan=False) + "\n").encode()
        try:
            with self._send_lock:
                sock.sendall(line)
        except OSError as error:
            self._drop(sock, f"send failed: {error}")

    # --- connection ----------------------------------------------------------------------

    def _connect_with_retries(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        backoff_s = self.timing.backoff_initial_s
        while True:
            try:
                self._connect_once()
                return
            except AuthenticationError:
                raise
            except (OSError, LinkError) as error:
                self.last_error = str(error)
                if time.monotonic() + backoff_s > deadline:
                    raise LinkError(
                        f"cannot reach the EV3 agent at {self.host}:{self.port}: {error}"
                    ) from error
            time.sleep(backoff_s)
            backoff_s = min(2.0 * backoff_s, self.timing.backoff_max_s)

    def _connect_once(self) -> None:
        sock = socket.create_connection(
            (self.host, self.port), timeout=self.timing.connect_timeout_s
        )
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            hello: dict[str, Any] = {
                "type": "hello",
                "version": PROTOCOL_VERSION,
                "token": self._token,
                "client_id": self.client_id,
            }
            if self._agent_id is not None:
                hello["resume_from"] = self._last_aseq
            sock.sendall((json.dumps(hello) + "\n").encode())
            welcome, leftover = _read_first_line(sock, self.timing.connect_timeout_s)
        except BaseException:
            _close_socket(sock)
            raise
        if welcome.get("type") == "error":
            _close_socket(sock)
            code = welcome.get("code")
            text = f"EV3 agent refused the connection: {code}: {welcome.get('message')}"
            if code in ("bad_token", "version_mismatch", "not_authenticated"):
                self.last_error = text
                raise AuthenticationError(text)
            raise LinkError(text)
        if welcome.get("type") != "welcome":
            _close_socket(sock)
            raise LinkError(f"EV3 agent answered {welcome.get('type')!r} instead of welcome")
        sock.settimeout(0.2)
        with self._cond:
            self._adopt_welcome(welcome)
            self._sock = sock
            self._connected = True
            self._last_rx_s = time.monotonic()
            self.last_error = None
            resend = [m for s, m in sorted(self._pending.items()) if s > welcome["last_seq"]]
            reader = threading.Thread(
                target=self._read_loop, args=(sock, leftover), name="ev3-reader", daemon=True
            )
            reader.start()
            self._cond.notify_all()
        for message in resend:
            self._send(message)

    def _adopt_welcome(self, welcome: dict[str, Any]) -> None:
        """A restarted agent starts its counts anew; a resumed one may have lost some telemetry."""
        agent_id = str(welcome["agent_id"])
        new_agent = agent_id != self._agent_id
        if new_agent:
            if self._agent_id is not None:
                log.warning("the EV3 agent restarted; its counters start again")
            self._agent_id = agent_id
            self._last_aseq = 0
        elif welcome.get("oldest_aseq", 0) > self._last_aseq + 1:
            self.telemetry_gaps += welcome["oldest_aseq"] - self._last_aseq - 1
            log.warning("the EV3 agent no longer holds all telemetry we missed")
        self.on_welcome(welcome, new_agent)
        self.welcome = welcome

    def _drop(self, sock: socket.socket, reason: str) -> None:
        """Mark the line down (once per socket) and start reconnecting in the background."""
        with self._cond:
            if self._sock is not sock:
                return
            self._sock = None
            self._connected = False
            self.last_error = reason
            start = not self._closed and not self._reconnecting
            self._reconnecting = self._reconnecting or start
            self._cond.notify_all()
        _close_socket(sock)
        log.warning("EV3 link down: %s", reason)
        self._notify(False, reason)
        if start:
            threading.Thread(target=self._reconnect_loop, name="ev3-reconnect", daemon=True).start()

    def _reconnect_loop(self) -> None:
        backoff_s = self.timing.backoff_initial_s
        try:
            while not self._closed:
                try:
                    self._connect_once()
                    self.reconnect_count += 1
                    log.info("EV3 link up again")
                    self._notify(True, None)
                    return
                except AuthenticationError as error:
                    self.last_error = str(error)
                    return
                except (OSError, LinkError) as error:
                    self.last_error = f"reconnecting: {error}"
                time.sleep(backoff_s)
                backoff_s = min(2.0 * backoff_s, self.timing.backoff_max_s)
        finally:
            with self._cond:
                self._reconnecting = False

    def _notify(self, connected: bool, reason: str | None) -> None:
        if self.on_connection_change is None:
            return
        try:
            self.on_connection_change(connected, reason)
        except Exception:  # a broken observer must not stop the reconnects
            log.exception("on_connection_change failed")

    def _ping_loop(self) -> None:
        while not self._closed:
            time.sleep(self.timing.ping_interval_s)
            sock = self._sock
            if sock is None:
                continue
            if time.monotonic() - self._last_rx_s > self.timing.liveness_timeout_s:
                self._drop(sock, "the agent stopped answering")
                continue
            self._send({"type": "ping"})

    # --- incoming ------------------------------------------------------------------------

    def _read_loop(self, sock: socket.socket, buffer: bytes) -> None:
        while True:
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                if line.strip():
                    self._handle_line(line)
            if self._sock is not sock:
                return
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as error:
                self._drop(sock, f"receive failed: {error}")
                return
            if not data:
                self._drop(sock, "the agent closed the connection")
                return
            self._last_rx_s = time.monotonic()
            buffer += data

    def _handle_line(self, line: bytes) -> None:
        try:
            message = json.loads(line)
        except ValueError:
            log.warning("EV3 agent sent a line that is not JSON: %r", line[:200])
            return
        if not isinstance(message, dict):
            return
        with self._cond:
            aseq = message.get("aseq")
            if isinstance(aseq, int):
                if aseq <= self._last_aseq:
                    return  # replayed after a reconnect, already handled
                if aseq > self._last_aseq + 1 and self._last_aseq > 0:
                    self.telemetry_gaps += aseq - self._last_aseq - 1
                self._last_aseq = aseq
            context = self.on_message(message)
            kind, seq = message.get("type"), message.get("seq")
            terminal = kind in ("done", "scan", "status") or (kind == "error" and seq is not None)
            if terminal and seq in self._pending:
                self._results[seq] = (message, context)
            self._cond.notify_all()


def _read_first_line(sock: socket.socket, timeout_s: float) -> tuple[dict[str, Any], bytes]:
    """The agent's first reply (welcome or error) and whatever followed it."""
    deadline = time.monotonic() + timeout_s
    buffer = b""
    while b"\n" not in buffer:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LinkError("the EV3 agent did not answer the hello")
        sock.settimeout(remaining)
        data = sock.recv(65536)
        if not data:
            raise LinkError("the EV3 agent closed the connection during the handshake")
        buffer += data
    line, rest = buffer.split(b"\n", 1)
    try:
        message = json.loads(line)
    except ValueError as error:
        raise LinkError(f"the EV3 agent's first line is not JSON: {error}") from error
    if not isinstance(message, dict):
        raise LinkError("the EV3 agent's first line is not a JSON object")
    return message, rest


def _close_socket(sock: socket.socket) -> None:
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        sock.close()
