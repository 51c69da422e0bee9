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

The peer is not trusted to be an agent (docs/security.md, "The robot link"): a line
longer than MAX_LINE_BYTES drops the connection, each received byte is scanned for the
newline once, a welcome that lacks what we need is an IncompatibleAgentError, and a
connection that drops at once does not reset the reconnect backoff.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from backend.links.base import LinkError

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
"""The agent protocol version this channel speaks (ev3_agent/agent_protocol.py)."""
DEFAULT_AGENT_PORT = 8765
"""The TCP port ev3_agent.py listens on unless told otherwise (ev3_agent/agent_config.py)."""

MAX_LINE_BYTES = 1024 * 1024
"""The longest line taken from the agent (its longest, a scan, is a few kB): memory stays bounded."""
WELCOME_FIELDS = ("agent_id", "last_seq")
"""What the channel needs from a welcome (EV3Link checks the robot's calibration)."""

Context = TypeVar("Context")
"""What the receiver of the messages notes beside a command's reply (EV3Link: the odometry)."""

SocketAddress = tuple[socket.AddressFamily, tuple[Any, ...]]
"""A resolved address to connect to: its family and the sockaddr, as getaddrinfo gives them."""


class AgentRefusedError(LinkError):
    """An agent answered the hello with an error (docs/ev3_protocol.md, "Errors").

    ``code`` is the agent's error code (``bad_token``, ``busy``, ``throttled``, ...),
    ``detail`` its message. Those the subclasses name are final for the first connection;
    the others (``throttled``, ``timeout``) are tried again until the connect timeout."""

    def __init__(self, text: str, code: str, detail: str) -> None:
        super().__init__(text)
        self.code = code
        self.detail = detail


class AuthenticationError(AgentRefusedError):
    """The agent refused us (wrong token, other protocol version): retrying will not help."""


class AgentBusyError(AgentRefusedError):
    """Another controller is connected to the agent (one at a time): it must let go first.

    The first connection gives up at once (what holds the agent will not let go within a
    connect timeout); a reconnect tries again with its backoff."""


class AgentUnreachableError(LinkError):
    """Nothing that speaks the agent protocol answered: refused, timed out, reset, a foreign
    banner, not JSON, closed during the handshake.

    The message says which, for logs and the command line; the service tells its clients
    one sentence for all of them, so that it cannot be used to probe ports.
    """


OTHER_AGENT_VERSION = (
    "it is an ev3_agent of another version: run the one that comes with this server"
)
"""What to do about a welcome that lacks what this server needs."""


class IncompatibleAgentError(LinkError):
    """The agent answered, but its welcome lacks what this server needs: retrying will not help.

    ``problem`` is what is wrong, of the agent ("welcome lacks robot"), ``remedy`` what to do;
    the message says both, the agent named."""

    def __init__(self, problem: str, remedy: str = OTHER_AGENT_VERSION) -> None:
        super().__init__(f"the EV3 agent's {problem}; {remedy}")
        self.problem = problem
        self.remedy = remedy


class LineTooLongError(LinkError):
    """The peer sent more than MAX_LINE_BYTES without a newline."""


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
    stable_after_s: float = 5.0  # up this long, or a command answered: the backoff starts anew


class AgentChannel(Generic[Context]):
    """Commands out, each answered by one terminal reply; telemetry in, every message once.

    ``on_welcome(welcome, new_agent)`` is called on every connect, ``new_agent`` True the
    first time and after the agent restarted (its counters started again).
    ``on_message(message)`` is called for every message from the agent, in order, each once
    across reconnects; what it returns for the terminal reply of a command comes back from
    :meth:`request` beside that reply, taken at the very moment the reply arrived. Both run
    on the channel's threads under its lock: they must be quick and must not call back in.
    ``on_connection_change(connected, reason)`` is called from a background thread whenever
    the line goes down or comes back. ``addresses`` are where to connect, already resolved
    (the service passes the ones it checked, so the host is never resolved again); without
    them ``host`` is resolved on each connect.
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
        addresses: Sequence[SocketAddress] | None = None,
    ) -> None:
        """Does not connect yet: :meth:`connect` does."""
        self.on_welcome = on_welcome
        self.on_message = on_message
        self.on_connection_change = on_connection_change
        self.host, self.port = host, int(port)
        self.addresses = tuple(addresses) if addresses is not None else None
        self._token = token
        self.client_id = client_id or uuid.uuid4().hex
        self.timing = timing

        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._connected = False
        self._closed = False
        self._up_since_s = time.monotonic()
        self._answered_on_line = False  # a command got its reply on the current connection
        self._retry_delay_s = 0.0  # the wait before the next reconnect attempt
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
        for loop, name in ((self._ping_loop, "ev3-ping"), (self._reconnect_loop, "ev3-reconnect")):
            threading.Thread(target=loop, name=name, daemon=True).start()

    def close(self) -> None:
        """Hang up for good: requests waiting for a reply raise LinkError, nothing reconnects,
        and the agent is free for another controller as soon as it sees the line close."""
        with self._cond:
            self._closed = True
            sock, self._sock = self._sock, None
            self._connected = False
            self.last_error = None  # let go on purpose: nothing is wrong with the line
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
        """Retry until ``timeout_s``; finding no agent always takes all of it, so that how long
        the failure took does not tell a refused port (at once) from a silent one either."""
        deadline = time.monotonic() + timeout_s
        delay_s = self.timing.backoff_initial_s
        refusal: AgentRefusedError | None = None  # an agent answered: it says what is wrong
        while True:
            try:
                self._connect_once(deadline - time.monotonic())
                return
            except (AuthenticationError, AgentBusyError, IncompatibleAgentError) as error:
                self.last_error = str(error)
                raise
            except AgentRefusedError as error:
                self.last_error = str(error)
                failure: LinkError = error
                refusal = error
            except LinkError as error:
                self.last_error = str(error)
                failure = error
            remaining_s = deadline - time.monotonic()
            if remaining_s <= delay_s:
                time.sleep(max(remaining_s, 0.0))
                if refusal is not None:  # not the attempt the deadline cut short after it
                    raise refusal
                if isinstance(failure, AgentUnreachableError):
                    raise AgentUnreachableError(
                        f"cannot reach an EV3 agent at {self.host}:{self.port}: {failure}"
                    ) from failure
                raise failure
            time.sleep(delay_s)
            delay_s = min(2.0 * delay_s, self.timing.backoff_max_s)

    def _open_socket(self, timeout_s: float) -> socket.socket:
        """A TCP connection to the first of ``addresses`` that takes it (or to ``host``)."""
        if self.addresses is None:
            return socket.create_connection((self.host, self.port), timeout=max(timeout_s, 0.001))
        deadline = time.monotonic() + timeout_s
        failure: OSError = OSError("no address to connect to")
        for family, sockaddr in self.addresses:
            sock = socket.socket(family, socket.SOCK_STREAM)
            try:
                sock.settimeout(max(deadline - time.monotonic(), 0.001))
                sock.connect(sockaddr)
                return sock
            except OSError as error:
                _close_socket(sock)
                failure = error
        raise failure

    def _connect_once(self, timeout_s: float) -> None:
        """Connect, hello, welcome; AgentUnreachableError for anything that is not an agent."""
        deadline = time.monotonic() + timeout_s
        try:
            sock = self._open_socket(timeout_s)
        except OSError as error:
            raise AgentUnreachableError(f"connect failed: {error}") from error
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
            welcome, lines = _read_first_line(sock, deadline)
        except OSError as error:
            _close_socket(sock)
            raise AgentUnreachableError(f"the handshake failed: {error}") from error
        except BaseException:
            _close_socket(sock)
            raise
        if welcome.get("type") == "error":
            _close_socket(sock)
            code, detail = str(welcome.get("code")), str(welcome.get("message"))
            text = f"the EV3 agent refused the connection: {code}: {detail}"
            if code in ("bad_token", "version_mismatch", "not_authenticated"):
                raise AuthenticationError(text, code, detail)
            if code == "busy":
                raise AgentBusyError(text, code, detail)
            raise AgentRefusedError(text, code, detail)
        if welcome.get("type") != "welcome":
            _close_socket(sock)
            raise AgentUnreachableError(
                f"the first line is a {welcome.get('type')!r} message, not a welcome"
            )
        sock.settimeout(0.2)
        with self._cond:
            if self._closed:  # closed while we connected: hang up, do not come alive again
                _close_socket(sock)
                raise LinkError("the EV3 link is closed")
            try:
                self._adopt_welcome(welcome)
            except BaseException:
                _close_socket(sock)
                raise
            self._sock = sock
            self._connected = True
            self._up_since_s = self._last_rx_s = time.monotonic()
            self._answered_on_line = False
            self.last_error = None
            resend = [m for s, m in sorted(self._pending.items()) if s > welcome["last_seq"]]
            reader = threading.Thread(
                target=self._read_loop, args=(sock, lines), name="ev3-reader", daemon=True
            )
            reader.start()
            self._cond.notify_all()
        for message in resend:
            self._send(message)

    def _adopt_welcome(self, welcome: dict[str, Any]) -> None:
        """A restarted agent starts its counts anew; a resumed one may have lost some telemetry.

        Checked, and passed to ``on_welcome``, before anything changes here: a welcome that
        is refused leaves the channel as it was."""
        _check_welcome(welcome)
        agent_id = str(welcome["agent_id"])
        new_agent = agent_id != self._agent_id
        self.on_welcome(welcome, new_agent)
        if new_agent:
            if self._agent_id is not None:
                log.warning("the EV3 agent restarted; its counters start again")
            self._agent_id = agent_id
            self._last_aseq = 0
        elif welcome.get("oldest_aseq", 0) > self._last_aseq + 1:
            self.telemetry_gaps += welcome["oldest_aseq"] - self._last_aseq - 1
            log.warning("the EV3 agent no longer holds all telemetry we missed")
        self.welcome = welcome

    def _drop(self, sock: socket.socket, reason: str) -> None:
        """Mark the line down (once per socket); the reconnect loop takes it from there.

        Only a line that worked (up for ``stable_after_s``, or a command answered) lets the
        next attempt come at once; one that dropped at once backs off further, so a peer that
        welcomes and hangs up is not called ever faster."""
        with self._cond:
            if self._sock is not sock:
                return
            self._sock = None
            self._connected = False
            self.last_error = reason
            up_s = time.monotonic() - self._up_since_s
            if self._answered_on_line or up_s >= self.timing.stable_after_s:
                self._retry_delay_s = 0.0
            else:
                self._retry_delay_s = self._next_retry_delay_s()
            self._cond.notify_all()
        _close_socket(sock)
        log.warning("EV3 link down: %s", reason)
        self._notify(False, reason)

    def _next_retry_delay_s(self) -> float:
        if self._retry_delay_s <= 0.0:
            return self.timing.backoff_initial_s
        return min(2.0 * self._retry_delay_s, self.timing.backoff_max_s)

    def _reconnect_loop(self) -> None:
        """Wait for the line to drop, then reconnect with backoff; until close or a refusal."""
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._closed or self._sock is None)
                if not self._closed:
                    self._cond.wait_for(lambda: self._closed, timeout=self._retry_delay_s)
                if self._closed:
                    return
            try:
                self._connect_once(self.timing.connect_timeout_s)
            except (AuthenticationError, IncompatibleAgentError) as error:
                self.last_error = str(error)
                log.warning("EV3 link: no more reconnects: %s", error)
                return
            except LinkError as error:
                self.last_error = f"reconnecting: {error}"
                with self._cond:
                    self._retry_delay_s = self._next_retry_delay_s()
                continue
            self.reconnect_count += 1
            log.info("EV3 link up again")
            self._notify(True, None)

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

    def _read_loop(self, sock: socket.socket, lines: _LineReader) -> None:
        pending = lines.take()
        while True:
            for line in pending:
                if line.strip():
                    self._handle_line(line)
            if self._sock is not sock:
                return
            try:
                data = sock.recv(65536)
            except TimeoutError:
                pending = []
                continue
            except OSError as error:
                self._drop(sock, f"receive failed: {error}")
                return
            if not data:
                self._drop(sock, "the agent closed the connection")
                return
            self._last_rx_s = time.monotonic()
            try:
                lines.feed(data)
            except LineTooLongError as error:
                self._drop(sock, f"the EV3 agent sent {error}; the connection was dropped")
                return
            pending = lines.take()

    def _handle_line(self, line: bytes) -> None:
        try:
            message = json.loads(line)
        except (ValueError, RecursionError):  # RecursionError: nested a million deep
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
                self._answered_on_line = True
            self._cond.notify_all()


class _LineReader:
    """Splits the bytes from the agent into lines, looking at each byte once; LineTooLongError
    when more than ``max_line_bytes`` arrive without a newline (neither memory nor the time
    spent scanning may grow with what a peer sends)."""

    def __init__(self, max_line_bytes: int = MAX_LINE_BYTES) -> None:
        self.max_line_bytes = max_line_bytes
        self._buffer = bytearray()
        self._scanned = 0  # the first bytes of _buffer, known to hold no newline
        self._lines: list[bytes] = []  # complete lines not taken yet

    def feed(self, data: bytes) -> None:
        """Take in received bytes; the lines they complete wait for :meth:`take`."""
        buffer = self._buffer
        buffer += data
        start = 0
        while (end := buffer.find(b"\n", self._scanned)) >= 0:
            if end - start > self.max_line_bytes:
                raise LineTooLongError(self._too_long())
            self._lines.append(bytes(buffer[start:end]))
            start = self._scanned = end + 1
        del buffer[:start]
        self._scanned = len(buffer)
        if len(buffer) > self.max_line_bytes:
            raise LineTooLongError(self._too_long())

    def take(self) -> list[bytes]:
        """The complete lines received and not taken yet, oldest first."""
        lines, self._lines = self._lines, []
        return lines

    def take_first(self) -> bytes | None:
        """The oldest complete line not taken yet, if there is one."""
        return self._lines.pop(0) if self._lines else None

    def _too_long(self) -> str:
        return f"a line longer than {self.max_line_bytes / (1024 * 1024):g} MiB"


def _read_first_line(sock: socket.socket, deadline_s: float) -> tuple[dict[str, Any], _LineReader]:
    """The agent's first reply (welcome or error), and the reader holding what followed it."""
    reader = _LineReader()
    while (first := reader.take_first()) is None:
        remaining_s = deadline_s - time.monotonic()
        if remaining_s <= 0:
            raise AgentUnreachableError("no answer to the hello")
        sock.settimeout(remaining_s)
        data = sock.recv(65536)
        if not data:
            raise AgentUnreachableError("the peer closed the connection during the handshake")
        try:
            reader.feed(data)
        except LineTooLongError as error:
            raise AgentUnreachableError(f"the peer's first line is {error}") from error
    try:
        message = json.loads(first)
    except (ValueError, RecursionError) as error:
        raise AgentUnreachableError(f"the peer's first line is not JSON: {error}") from error
    if not isinstance(message, dict):
        raise AgentUnreachableError("the peer's first line is not a JSON object")
    return message, reader


def _check_welcome(welcome: dict[str, Any]) -> None:
    """IncompatibleAgentError unless the welcome has what the channel relies on."""
    missing = [name for name in WELCOME_FIELDS if name not in welcome]
    if missing:
        raise IncompatibleAgentError(f"welcome lacks {', '.join(missing)}")
    for name in ("last_seq", "oldest_aseq"):
        value = welcome.get(name, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise IncompatibleAgentError(f"welcome has {name} = {value!r}, not a count")


def _close_socket(sock: socket.socket) -> None:
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        sock.close()
