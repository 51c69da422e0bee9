"""The agent's side of the line to the controller: connections, the handshake, sequence numbers.

Why it is built this way (docs/ev3_protocol.md has the wire format):

- One controller at a time, authenticated by the token in its first message
  (agent_auth: compared in constant time, wrong ones slowed down);
  the same client (``client_id``) takes over its own stale connection, anyone
  else is refused as busy while a controller is connected.
- Every command carries the controller's ``seq``; a seq already seen is
  acknowledged as a duplicate and not handed on again (a reconnecting
  controller may resend). A seq too far ahead (agent_protocol.SEQ_WINDOW) is
  refused, not taken as the new highest: it would make every later command a
  duplicate.
- Everything the controller must not miss (encoder samples, scans, command
  results, errors about commands, stops) is numbered with ``aseq`` and kept in
  a bounded TelemetryLog; on reconnect the controller asks to resume after the
  last aseq it saw and gets the rest, in order, before anything new.

What the commands mean, and the safety stop, is the server's (agent_server.py):
the channel calls ``stop_motors(reason)`` when a controller goes or is replaced,
and hands every new command to ``on_command(message)``. It holds the server's
``guard`` (its state lock) while it swaps controllers, so the server's dead-man
check sees either the old controller or the new one, never neither by mistake.

Python 3.5, standard library only.
"""

import binascii
import collections
import logging
import os
import select
import socket
import threading
import time

import agent_auth
import agent_config
import agent_protocol
from agent_protocol import ProtocolError, encode

log = logging.getLogger("ev3_agent")

SELECT_PERIOD_S = 0.05
"""How often a reader wakes up without data (to notice a shutdown or an idle controller)."""
SEND_TIMEOUT_S = 2.0
"""A controller that does not take our data for this long counts as gone."""


class TelemetryLog(object):
    """Numbers the agent's telemetry (aseq) and keeps the most recent lines for a resume."""

    def __init__(self, capacity):
        self._entries = collections.deque(maxlen=capacity)
        self.last_aseq = 0

    def record(self, message):
        self.last_aseq += 1
        message["aseq"] = self.last_aseq
        line = encode(message)
        self._entries.append((self.last_aseq, line))
        return line

    def oldest_aseq(self):
        return self._entries[0][0] if self._entries else self.last_aseq + 1

    def since(self, aseq):
        return [line for number, line in self._entries if number > aseq]


class _Connection(object):
    """One TCP connection; sends are serialised, a failed send marks it dead."""

    def __init__(self, sock, address):
        self.sock = sock
        self.address = address
        self.alive = True
        self.client_id = None
        self.last_message_s = time.monotonic()
        self._send_lock = threading.Lock()

    def send(self, line):
        if not self.alive:
            return False
        try:
            with self._send_lock:
                self.sock.sendall(line)
            return True
        except (OSError, socket.timeout):
            self.alive = False
            return False

    def closed_by_peer(self):
        """Whether the other end has closed (its reader may not have noticed yet)."""
        try:
            readable, _, _ = select.select([self.sock], [], [], 0)
            return bool(readable) and self.sock.recv(1, socket.MSG_PEEK) == b""
        except (OSError, ValueError):
            return True

    def close(self):
        self.alive = False
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        try:
            self.sock.close()
        except OSError:
            pass


class AgentChannel(object):
    """Listens, authenticates one controller at a time, numbers and replays telemetry.

    ``config``: the agent's settings (token, timeouts, telemetry buffer, robot).
    ``hardware_name`` and ``clock_s()`` go into the welcome and the pongs.
    ``guard``: the server's state lock, held while a controller is attached or detached.
    ``shutdown``: a threading.Event; once set, the accept and read loops end.
    ``motion_active()``: whether a motor may turn (an idle controller is closed only if not).
    ``stop_motors(reason)``: the server's emergency stop ("reconnect", "disconnect").
    ``on_command(message)``: a new, valid command, already acknowledged.
    """

    def __init__(
        self,
        config,
        hardware_name,
        clock_s,
        guard,
        shutdown,
        motion_active,
        stop_motors,
        on_command,
    ):
        self.config = config
        self.hardware_name = hardware_name
        self._clock_s = clock_s
        self._guard = guard
        self._shutdown = shutdown
        self._motion_active = motion_active
        self._stop_motors = stop_motors
        self._on_command = on_command
        self.agent_id = binascii.hexlify(os.urandom(8)).decode("ascii")
        if not config.get("token"):
            raise ValueError("the agent needs a token (agent_config.new_token makes one)")
        self._gate = agent_auth.TokenGate(config["token"])
        self._telemetry = TelemetryLog(config["telemetry_buffer"])
        self._telemetry_lock = threading.RLock()  # taken after the guard, never before it
        self._controller = None
        self._client_id = None
        self._last_seq = 0
        self._listener = None

    # --- listening -----------------------------------------------------------------------

    def bind(self, host, port):
        """Open the listening socket; returns the port (pass 0 for a free one)."""
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((host, port))
        listener.listen(4)
        listener.settimeout(0.2)
        self._listener = listener
        return listener.getsockname()[1]

    @property
    def listening(self):
        return self._listener is not None

    def serve_forever(self):
        """Accept connections until shutdown; each is served on its own thread. Call bind first."""
        while not self._shutdown.is_set():
            try:
                sock, address = self._listener.accept()
            except socket.timeout:
                self._gate.forget_expired()
                continue
            except OSError:
                if self._shutdown.is_set():
                    break
                raise
            thread = threading.Thread(target=self._serve_connection, args=(sock, address))
            thread.daemon = True
            thread.start()

    def close(self):
        """Drop the controller (the server has stopped the motors) and stop listening."""
        with self._telemetry_lock:
            controller = self._controller
            self._controller = None
        if controller is not None:
            controller.close()
        if self._listener is not None:
            try:
                self._listener.close()
            except OSError:
                pass

    # --- telemetry -----------------------------------------------------------------------

    def publish(self, message):
        """Number, keep and send a message the controller must not miss."""
        with self._telemetry_lock:
            line = self._telemetry.record(message)
            if self._controller is not None:
                self._controller.send(line)

    def publish_reading(self, read):
        """Publish what ``read()`` returns, read under the telemetry lock: readings go out in
        the order they were taken."""
        with self._telemetry_lock:
            self.publish(read())

    def controller_silence_s(self, now):
        """Seconds since the controller's last valid message; None without a live controller.

        Call it holding the guard, so no controller is attached meanwhile.
        """
        controller = self._controller
        if controller is None or not controller.alive:
            return None
        return now - controller.last_message_s

    def _send_live(self, connection, message):
        """A reply that only makes sense on this connection (not numbered, not kept)."""
        connection.send(encode(message))

    # --- connections ---------------------------------------------------------------------

    def _serve_connection(self, sock, address):
        connection = _Connection(sock, address)
        lines = agent_protocol.LineBuffer()
        try:
            sock.settimeout(SEND_TIMEOUT_S)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            pending = []
            hello = self._handshake(connection, lines, pending)
            if hello is None or not self._attach(connection, hello):
                return
            log.info("controller %s connected from %s", connection.client_id, address)
            for item in pending:
                self._handle_item(connection, item)
            self._read_loop(connection, lines)
        except Exception:
            log.exception("connection from %s", address)
        finally:
            self._detach(connection)
            connection.close()

    def _receive(self, connection, lines, timeout_s):
        """Items (lines or errors) from the socket; None at end of stream, [] on timeout."""
        try:
            readable, _, _ = select.select([connection.sock], [], [], timeout_s)
        except (OSError, ValueError):  # closed under us, by a takeover or a shutdown
            return None
        if not readable:
            return []
        try:
            data = connection.sock.recv(4096)
        except (OSError, socket.timeout):
            return None
        if not data:
            return None
        return lines.feed(data)

    def _handshake(self, connection, lines, pending):
        """The first message must be a hello with the right token; anything else closes."""
        deadline = time.monotonic() + float(self.config["handshake_timeout_s"])
        while time.monotonic() < deadline:
            items = self._receive(connection, lines, SELECT_PERIOD_S)
            if items is None:
                return None
            if not items:
                continue
            first, pending[:] = items[0], items[1:]
            try:
                if isinstance(first, ProtocolError):
                    raise first
                message = agent_protocol.parse_message(first)
                if message["type"] != "hello":
                    raise ProtocolError(
                        "not_authenticated", "the first message must be a hello with the token"
                    )
                if message["version"] != agent_protocol.PROTOCOL_VERSION:
                    raise ProtocolError(
                        "version_mismatch",
                        "this agent speaks protocol version %d, not %d"
                        % (agent_protocol.PROTOCOL_VERSION, message["version"]),
                    )
                verdict = self._gate.check(message["token"], connection.address)
                if verdict == agent_auth.THROTTLED:
                    raise ProtocolError(
                        "throttled",
                        "too many wrong tokens: try again in %g s" % agent_auth.MAX_DELAY_S,
                    )
                if verdict == agent_auth.WRONG:
                    raise ProtocolError("bad_token", "wrong token")
            except ProtocolError as error:
                if error.code not in ("bad_token", "throttled"):  # the gate logs those, per burst
                    log.warning("handshake from %s refused: %s", connection.address, error.message)
                self._send_live(connection, error.to_message())
                return None
            return message
        self._send_live(
            connection, {"type": "error", "code": "timeout", "message": "no hello in time"}
        )
        return None

    def _attach(self, connection, hello):
        """Make this the controller; the same client takes over its own stale connection."""
        with self._guard:
            return self._attach_locked(connection, hello)

    def _attach_locked(self, connection, hello):
        client_id = hello.get("client_id", "")
        connection.client_id = client_id
        previous = self._controller
        if previous is not None and previous.alive and previous.client_id != client_id:
            if previous.closed_by_peer():
                log.info("controller %s left; %s takes over", previous.client_id, client_id)
            else:
                log.warning("refused %s: %s is connected", connection.address, previous.client_id)
                self._send_live(
                    connection,
                    {"type": "error", "code": "busy", "message": "another controller is connected"},
                )
                return False
        if previous is not None:
            self._stop_motors("reconnect")
            previous.close()
        with self._telemetry_lock:
            if client_id != self._client_id:
                self._client_id = client_id
                self._last_seq = 0
            resume_from = hello.get("resume_from")
            welcome = {
                "type": "welcome",
                "version": agent_protocol.PROTOCOL_VERSION,
                "agent_id": self.agent_id,
                "hardware": self.hardware_name,
                "last_seq": self._last_seq,
                "last_aseq": self._telemetry.last_aseq,
                "oldest_aseq": self._telemetry.oldest_aseq(),
                "deadman_s": float(self.config["deadman_s"]),
                "telemetry_hz": float(self.config["telemetry_hz"]),
                "robot": agent_config.robot_description(self.config),
            }
            connection.last_message_s = time.monotonic()
            self._send_live(connection, welcome)
            if resume_from is not None:
                for line in self._telemetry.since(resume_from):
                    connection.send(line)
            self._controller = connection
        return True

    def _detach(self, connection):
        # Check and stop under the guard, which _attach holds too: a new controller
        # is either attached after this stop, or this connection is no longer the controller.
        with self._guard:
            with self._telemetry_lock:
                if self._controller is not connection:
                    return
                self._controller = None
            log.info("controller %s disconnected", connection.client_id)
            self._stop_motors("disconnect")

    def _read_loop(self, connection, lines):
        idle_timeout_s = float(self.config["idle_timeout_s"])
        while connection.alive and not self._shutdown.is_set():
            items = self._receive(connection, lines, SELECT_PERIOD_S)
            if items is None:
                return
            for item in items:
                self._handle_item(connection, item)
            if (
                not self._motion_active()
                and time.monotonic() - connection.last_message_s > idle_timeout_s
            ):
                self._send_live(
                    connection,
                    {"type": "error", "code": "idle_timeout", "message": "no message, closing"},
                )
                return

    # --- messages ------------------------------------------------------------------------

    def _handle_item(self, connection, item):
        """One line from the controller; errors are answered, never raised."""
        try:
            if isinstance(item, ProtocolError):
                raise item
            message = agent_protocol.parse_message(item)
        except ProtocolError as error:
            self._send_live(connection, error.to_message())
            return
        if connection is not self._controller:
            return  # a connection taken over by its own reconnect: its last lines are void
        connection.last_message_s = time.monotonic()
        kind = message["type"]
        if kind == "ping":
            self._send_live(connection, {"type": "pong", "t": self._clock_s()})
            return
        if kind == "hello":
            self._send_live(
                connection,
                {"type": "error", "code": "bad_message", "message": "already authenticated"},
            )
            return
        self._acknowledge(connection, message)

    def _acknowledge(self, connection, message):
        """Ack every command in the seq window; hand on only those not seen before."""
        seq = message["seq"]
        with self._telemetry_lock:
            problem = agent_protocol.seq_problem(seq, self._last_seq)
            duplicate = seq <= self._last_seq
            if problem is None and not duplicate:
                self._last_seq = seq
        if problem is not None:  # not taken: the next seq in the window still runs
            self._send_live(
                connection, {"type": "error", "code": "bad_seq", "seq": seq, "message": problem}
            )
            return
        self._send_live(connection, {"type": "ack", "seq": seq, "duplicate": duplicate})
        if duplicate:
            return
        self._on_command(message)
