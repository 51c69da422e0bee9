"""The agent's TCP server: one controller at a time, a token handshake, a dead-man timer.

Why it is built this way (docs/ev3_protocol.md has the wire format):

- Commands run one after the other on a worker thread, so a move and a turn are
  never mixed; ``stop`` and ``drive`` pre-empt whatever runs or waits. Every
  command carries the controller's ``seq``; a seq already seen is acknowledged
  as a duplicate and not applied again (a reconnecting controller may resend).
- Everything the controller must not miss (encoder samples, scans, command
  results, errors about commands, stops) is numbered with ``aseq`` and kept in
  a bounded buffer; on reconnect the controller asks to resume after the last
  aseq it saw and gets the rest, in order, before anything new.
- Safety: the motors stop the moment the connection drops, when nothing valid
  arrives within ``deadman_s`` while anything moves, and on any exception. A
  generation counter cancels every command that was queued before a stop, so a
  command dequeued just before a disconnect cannot start the motors after it.

The hardware object (hardware_ev3dev.EV3DevHardware or hardware_sim.SimHardware)
provides: name, clock_s(), encoder_counts() -> (left, right) tacho counts,
drive(left_deg_per_s, right_deg_per_s) (non-blocking, called under the agent's
state lock), run_for_degrees(left_deg_per_s, right_deg_per_s, degrees,
cancelled, guard) -> "completed" | "cancelled" | "stalled" | "timeout" and
scan(cancelled, guard) -> dict or None (both blocking; they start motors only
while holding ``guard`` and after checking ``cancelled()``, so a stop cannot
slip in between), stop() (thread-safe, from any thread), status() -> dict,
odom_extras() -> dict, close().

Python 3.5, standard library only.
"""

import binascii
import collections
import hmac
import logging
import math
import os
import queue
import select
import socket
import threading
import time

import agent_config
import agent_protocol
from agent_protocol import ProtocolError, encode

log = logging.getLogger("ev3_agent")

SELECT_PERIOD_S = 0.05
"""How often the reader wakes up without data; bounds the reaction to a dead-man expiry."""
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


class Agent(object):
    """Serves one controller at a time and drives ``hardware`` on its behalf."""

    def __init__(self, hardware, config):
        self.hardware = hardware
        self.config = config
        self.agent_id = binascii.hexlify(os.urandom(8)).decode("ascii")
        self._token = config["token"].encode("utf-8")
        self.deadman_s = float(config["deadman_s"])
        self._telemetry_period_s = 1.0 / float(config["telemetry_hz"])
        self._telemetry = TelemetryLog(config["telemetry_buffer"])
        self._telemetry_lock = threading.RLock()  # taken after _state_lock, never before it
        self._state_lock = threading.RLock()
        self._controller = None
        self._client_id = None
        self._last_seq = 0
        self._generation = 0
        self._driving = False
        self._command_moving = False  # a move or rotate runs the wheels
        self._scanning = False  # the turret turns
        self._commands = queue.Queue()
        self._shutdown = threading.Event()
        self._listener = None
        self._threads = []

    # --- lifecycle -----------------------------------------------------------------------

    def bind(self, host, port):
        """Open the listening socket; returns the port (pass 0 for a free one)."""
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((host, port))
        listener.listen(4)
        listener.settimeout(0.2)
        self._listener = listener
        return listener.getsockname()[1]

    def serve_forever(self):
        """Accept connections until shutdown(); each is served on its own thread."""
        if self._listener is None:
            self.bind(self.config["host"], self.config["port"])
        for target in (self._worker_loop, self._ticker_loop):
            thread = threading.Thread(target=target, name=target.__name__)
            thread.daemon = True
            thread.start()
            self._threads.append(thread)
        try:
            while not self._shutdown.is_set():
                try:
                    sock, address = self._listener.accept()
                except socket.timeout:
                    continue
                except OSError:
                    if self._shutdown.is_set():
                        break
                    raise
                thread = threading.Thread(target=self._serve_connection, args=(sock, address))
                thread.daemon = True
                thread.start()
        finally:
            self._safe_stop()

    def shutdown(self):
        """Stop serving: motors off, connections closed, threads told to end."""
        self._shutdown.set()
        self.emergency_stop("shutdown")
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
        self._commands.put(None)

    # --- safety --------------------------------------------------------------------------

    def motion_active(self):
        """Whether any motor may be turning: then the dead-man applies."""
        return self._driving or self._command_moving or self._scanning

    def _safe_stop(self):
        try:
            self.hardware.stop()
        except Exception:  # a stop must never take the agent down
            log.exception("hardware.stop failed")

    def emergency_stop(self, reason):
        """Stop the motors now and cancel every running or queued command."""
        with self._state_lock:
            self._generation += 1
            was_moving = self.motion_active()
            self._driving = False
            self._safe_stop()
        if was_moving:
            log.warning("motors stopped: %s", reason)
            self._publish({"type": "stopped", "reason": reason})
            self._publish_odom()

    # --- telemetry -----------------------------------------------------------------------

    def _publish(self, message):
        """Number, keep and send a message the controller must not miss."""
        with self._telemetry_lock:
            line = self._telemetry.record(message)
            if self._controller is not None:
                self._controller.send(line)

    def _publish_odom(self):
        # Read the counts under the telemetry lock, so samples go out in the order they were read.
        with self._telemetry_lock:
            try:
                left, right = self.hardware.encoder_counts()
                message = {"type": "odom", "t": self.hardware.clock_s(), "counts": [left, right]}
                message.update(self.hardware.odom_extras())
            except Exception as error:
                log.exception("reading the encoders failed")
                message = {"type": "error", "code": "hardware", "message": str(error)}
            self._publish(message)

    def _send_live(self, connection, message):
        """A reply that only makes sense on this connection (not numbered, not kept)."""
        connection.send(encode(message))

    def _ticker_loop(self):
        """Encoder samples while anything moves, and the dead-man check."""
        next_sample_s = time.monotonic()
        while not self._shutdown.is_set():
            time.sleep(min(SELECT_PERIOD_S, self._telemetry_period_s))
            try:
                if not self.motion_active():
                    continue
                with self._state_lock:  # the same lock as _attach: no new controller meanwhile
                    controller = self._controller
                    now = time.monotonic()
                    if controller is None or not controller.alive:
                        self.emergency_stop("disconnect")
                        continue
                    if now - controller.last_message_s > self.deadman_s:
                        self.emergency_stop("deadman")
                        continue
                wheels_turning = self._driving or self._command_moving
                if wheels_turning and now >= next_sample_s:
                    next_sample_s = now + self._telemetry_period_s
                    self._publish_odom()
            except Exception:
                log.exception("ticker")
                self.emergency_stop("error")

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
                if not hmac.compare_digest(message["token"].encode("utf-8"), self._token):
                    raise ProtocolError("bad_token", "wrong token")
            except ProtocolError as error:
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
        with self._state_lock:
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
            self.emergency_stop("reconnect")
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
                "hardware": self.hardware.name,
                "last_seq": self._last_seq,
                "last_aseq": self._telemetry.last_aseq,
                "oldest_aseq": self._telemetry.oldest_aseq(),
                "deadman_s": self.deadman_s,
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
        # Check and stop under the state lock, which _attach holds too: a new controller
        # is either attached after this stop, or this connection is no longer the controller.
        with self._state_lock:
            with self._telemetry_lock:
                if self._controller is not connection:
                    return
                self._controller = None
            log.info("controller %s disconnected", connection.client_id)
            self.emergency_stop("disconnect")

    def _read_loop(self, connection, lines):
        idle_timeout_s = float(self.config["idle_timeout_s"])
        while connection.alive and not self._shutdown.is_set():
            items = self._receive(connection, lines, SELECT_PERIOD_S)
            if items is None:
                return
            for item in items:
                self._handle_item(connection, item)
            if (
                not self.motion_active()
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
            self._send_live(connection, {"type": "pong", "t": self.hardware.clock_s()})
            return
        if kind == "hello":
            self._send_live(
                connection,
                {"type": "error", "code": "bad_message", "message": "already authenticated"},
            )
            return
        self._accept_command(connection, message)

    def _accept_command(self, connection, message):
        seq = message["seq"]
        with self._telemetry_lock:
            duplicate = seq <= self._last_seq
            if not duplicate:
                self._last_seq = seq
        self._send_live(connection, {"type": "ack", "seq": seq, "duplicate": duplicate})
        if duplicate:
            return
        problem = self._out_of_range(message)
        if problem:
            self._publish({"type": "error", "code": "out_of_range", "message": problem, "seq": seq})
            return
        kind = message["type"]
        if kind == "status":  # moves nothing: answered now, not after a running scan
            self._run_status(message)
            return
        with self._state_lock:
            if kind in ("stop", "drive"):
                self._generation += 1  # pre-empt: cancels what runs and what waits
                if kind == "stop":
                    self._driving = False
                    self._safe_stop()
            message["_generation"] = self._generation
        self._commands.put(message)

    def _out_of_range(self, message):
        limit = float(self.config["max_wheel_speed_deg_per_s"])
        kind = message["type"]
        if kind == "drive":
            for name in ("left_deg_per_s", "right_deg_per_s"):
                if abs(message[name]) > limit:
                    return "%s beyond the limit of %g deg/s" % (name, limit)
        if kind == "move":
            speed = self._wheel_speed_for_move(message)
            if speed > limit:
                return "the move needs %g deg/s of wheel speed, limit %g" % (speed, limit)
        if kind == "rotate":
            speed = self._wheel_speed_for_rotate(message)
            if speed > limit:
                return "the turn needs %g deg/s of wheel speed, limit %g" % (speed, limit)
        return None

    def _wheel_speed_for_move(self, message):
        speed_m_per_s = message.get("speed_m_per_s", self.config["move_speed_m_per_s"])
        return speed_m_per_s / (math.pi * self.config["wheel_diameter_m"]) * 360.0

    def _wheel_speed_for_rotate(self, message):
        speed_deg_per_s = message.get("speed_deg_per_s", self.config["rotate_speed_deg_per_s"])
        ratio = self.config["axle_track_m"] / self.config["wheel_diameter_m"]
        return speed_deg_per_s * ratio

    # --- the worker ----------------------------------------------------------------------

    def _worker_loop(self):
        while not self._shutdown.is_set():
            command = self._commands.get()
            if command is None:
                return
            seq = command["seq"]
            generation = command.pop("_generation")

            def cancelled(generation=generation):
                return generation != self._generation

            if cancelled():
                self._publish(
                    {"type": "error", "code": "cancelled", "seq": seq, "message": "pre-empted"}
                )
                continue
            try:
                self._run(command, cancelled)
            except Exception as error:
                log.exception("command %s failed", command["type"])
                with self._state_lock:
                    self._generation += 1
                    self._driving = False
                    self._safe_stop()
                self._publish(
                    {"type": "error", "code": "hardware", "seq": seq, "message": str(error)}
                )
            finally:
                self._command_moving = self._scanning = False

    def _done(self, command, result="completed"):
        left, right = self.hardware.encoder_counts()
        self._publish(
            {
                "type": "done",
                "seq": command["seq"],
                "command": command["type"],
                "result": result,
                "counts": [left, right],
                "t": self.hardware.clock_s(),
            }
        )

    def _end_drive(self):
        """A drive runs until the next command: stop it and take the sample that ends its arc."""
        with self._state_lock:
            if not self._driving:
                return
            self._driving = False
            self._safe_stop()
        self._publish_odom()

    def _run(self, command, cancelled):
        kind = command["type"]
        if kind == "status":
            self._run_status(command)
        elif kind == "stop":
            self._end_drive()
            self._safe_stop()
            self._done(command)
        elif kind == "drive":
            self._drive(command, cancelled)
        elif kind in ("move", "rotate"):
            self._end_drive()
            left, right, degrees = self._wheel_plan(command)
            self._publish_odom()
            self._command_moving = True
            try:
                result = self.hardware.run_for_degrees(
                    left, right, degrees, cancelled, self._state_lock
                )
            finally:
                self._command_moving = False
            self._publish_odom()
            self._done(command, result)
        elif kind == "scan":
            self._end_drive()
            self._scanning = True
            try:
                scan = self.hardware.scan(cancelled, self._state_lock)
            finally:
                self._scanning = False
            if scan is None:
                self._publish(
                    {
                        "type": "error",
                        "code": "cancelled",
                        "seq": command["seq"],
                        "message": "scan interrupted",
                    }
                )
                return
            scan.update({"type": "scan", "seq": command["seq"], "unit": self._scan_unit()})
            self._publish(scan)

    def _run_status(self, command):
        try:
            status = self.hardware.status()
        except Exception as error:
            log.exception("status failed")
            self._publish(
                {"type": "error", "code": "hardware", "seq": command["seq"], "message": str(error)}
            )
            return
        status.update({"type": "status", "seq": command["seq"], "hardware": self.hardware.name})
        self._publish(status)

    def _scan_unit(self):
        return "proximity" if self.config["sensor"] == "ir" else "cm"

    def _drive(self, command, cancelled):
        left = float(command["left_deg_per_s"])
        right = float(command["right_deg_per_s"])
        self._publish_odom()  # the speeds change here: this sample ends the previous arc
        with self._state_lock:
            if cancelled():
                result = "cancelled"
            elif left == 0.0 and right == 0.0:
                self._driving = False
                self._safe_stop()
                result = "completed"
            else:
                self.hardware.drive(left, right)
                self._driving = True
                result = "completed"
        self._done(command, result)

    def _wheel_plan(self, command):
        """MoveTank arguments (left speed, right speed, degrees) for a move or a turn."""
        wheel_circumference_m = math.pi * self.config["wheel_diameter_m"]
        if command["type"] == "move":
            speed = self._wheel_speed_for_move(command)
            degrees = abs(command["distance_m"]) / wheel_circumference_m * 360.0
            speed = math.copysign(speed, command["distance_m"])
            return speed, speed, degrees
        speed = self._wheel_speed_for_rotate(command)
        arc_m = math.radians(abs(command["angle_deg"])) * self.config["axle_track_m"] / 2.0
        degrees = arc_m / wheel_circumference_m * 360.0
        speed = math.copysign(speed, command["angle_deg"])
        return -speed, speed, degrees
