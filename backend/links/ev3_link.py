"""The robot link to a real EV3 running ev3_agent/, over TCP (docs/ev3_protocol.md).

The brick only drives and scans; everything else happens here, with the same
code as for the simulator: the encoder telemetry is integrated into odometry
with WheelOdometry sample by sample (so a move and a turn are never read as one
arc), raw IR proximity becomes metres through the simulator's calibration
curve, and the sensor geometry comes from the turret angles the agent reports.

A dropped connection is retried in the background with exponential backoff;
meanwhile ``connected`` is False and calls wait up to ``reconnect_timeout_s``
and then raise LinkError, so a session can pause and say so. Sequence numbers
make the drop harmless: every command carries a ``seq`` the agent de-duplicates,
every telemetry message an ``aseq``; after a reconnect the agent replays what
we missed, we skip what we already saw, and resend only the commands the agent
never received. A scan is thus neither lost nor counted twice.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.links.base import LinkError
from backend.sim.sensors import ULTRASONIC_MAX_RANGE_M, distance_from_proximity, make_sensor
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.odometry import WheelOdometry
from backend.slam.pose import Pose

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
"""The agent protocol version this link speaks (ev3_agent/agent_protocol.py)."""


class AuthenticationError(LinkError):
    """The agent refused us (wrong token, other protocol version, busy): retrying will not help."""


@dataclass(frozen=True)
class EV3Status:
    """The answer to ``status``: battery and what the brick detected."""

    battery_v: float | None
    devices: dict[str, Any]
    hardware: str


class EV3Link:
    """A RobotLink to an EV3 agent; see the module docstring."""

    def __init__(
        self,
        host: str,
        port: int,
        token: str,
        *,
        client_id: str | None = None,
        connect_timeout_s: float = 5.0,
        reconnect_timeout_s: float = 10.0,
        command_timeout_s: float = 60.0,
        ping_interval_s: float = 0.25,
        liveness_timeout_s: float = 2.0,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 2.0,
        on_connection_change: Callable[[bool, str | None], None] | None = None,
    ) -> None:
        """Connects at once (LinkError if the agent cannot be reached within connect_timeout_s).

        ``on_connection_change(connected, reason)`` is called from a background thread
        whenever the link goes down or comes back, so a session can pause and say why.
        """
        self.on_connection_change = on_connection_change
        self.host, self.port = host, int(port)
        self._token = token
        self.client_id = client_id or uuid.uuid4().hex
        self.connect_timeout_s = connect_timeout_s
        self.reconnect_timeout_s = reconnect_timeout_s
        self.command_timeout_s = command_timeout_s
        self.ping_interval_s = ping_interval_s
        self.liveness_timeout_s = liveness_timeout_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s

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
        self._results: dict[int, dict[str, Any]] = {}  # seq -> terminal reply
        self._odometry: WheelOdometry | None = None
        self._robot = RobotGeometry()  # replaced by the agent's calibration in welcome
        self._sensor: SensorGeometry = make_sensor("ir").geometry
        self.welcome: dict[str, Any] = {}
        self.last_error: str | None = None  # why the link is down, for the dashboard
        self.last_stop_reason: str | None = None  # the agent stopped on its own: deadman, ...
        self.last_truth: Pose | None = None  # sim agents only
        self.bump_count = 0  # moves that ended against a wall (the motors stalled)
        self.interrupted_count = 0  # commands cut short by a stop, a drop or the dead-man
        self.telemetry_gaps = 0  # aseq numbers the agent could no longer replay
        self.reconnect_count = 0
        self.last_status: EV3Status | None = None
        self.last_scan_raw: dict[str, Any] | None = None

        self._connect_with_retries(self.connect_timeout_s)
        self._pinger = threading.Thread(target=self._ping_loop, name="ev3-ping", daemon=True)
        self._pinger.start()

    # --- RobotLink -----------------------------------------------------------------------

    @property
    def robot(self) -> RobotGeometry:
        return self._robot

    @property
    def sensor(self) -> SensorGeometry:
        return self._sensor

    @property
    def connected(self) -> bool:
        return self._connected

    def scan(self) -> Observation:
        for _ in range(3):  # a scan cut short by a drop is taken again, never half-used
            reply = self._request({"type": "scan"})
            if reply["type"] == "scan":
                return self._observation(reply)
            if reply.get("code") != "cancelled":
                raise LinkError(f"EV3 scan failed: {reply.get('message')}")
        raise LinkError("EV3 scan interrupted three times in a row")

    def move(self, distance_m: float) -> None:
        self._motion({"type": "move", "distance_m": float(distance_m)})

    def rotate(self, angle_rad: float) -> None:
        self._motion({"type": "rotate", "angle_deg": math.degrees(angle_rad)})

    def drive(self, left_deg_per_s: float, right_deg_per_s: float) -> None:
        """Run the wheels until the next command (teleop); the agent's dead-man needs our pings."""
        self._motion(
            {
                "type": "drive",
                "left_deg_per_s": float(left_deg_per_s),
                "right_deg_per_s": float(right_deg_per_s),
            }
        )

    def stop(self) -> None:
        """Stop now; when the link is down the agent has already stopped the motors itself."""
        if not self._connected:
            return
        with contextlib.suppress(LinkError):
            self._request({"type": "stop"}, timeout_s=2.0, reconnect_timeout_s=0.0)

    def status(self) -> EV3Status:
        reply = self._request({"type": "status"}, timeout_s=5.0)
        if reply["type"] != "status":
            raise LinkError(f"EV3 status failed: {reply.get('message')}")
        self.last_status = EV3Status(
            battery_v=reply.get("battery_v"),
            devices=dict(reply.get("devices", {})),
            hardware=str(reply.get("hardware", "")),
        )
        return self.last_status

    def close(self) -> None:
        if self._closed:
            return
        self.stop()
        with self._cond:
            self._closed = True
            sock, self._sock = self._sock, None
            self._connected = False
            self._cond.notify_all()
        if sock is not None:
            _close_socket(sock)

    @property
    def odometry_pose(self) -> Pose:
        with self._cond:
            return self._odometry.pose if self._odometry is not None else Pose(0.0, 0.0, 0.0)

    # --- commands ------------------------------------------------------------------------

    def _motion(self, command: dict[str, Any]) -> None:
        reply = self._request(command)
        if reply["type"] == "error":
            if reply.get("code") == "cancelled":
                self.interrupted_count += 1
                return
            raise LinkError(f"EV3 {command['type']} failed: {reply.get('message')}")
        result = reply.get("result")
        if result == "stalled":
            self.bump_count += 1
        elif result in ("cancelled", "timeout"):
            self.interrupted_count += 1

    def _request(
        self,
        command: dict[str, Any],
        *,
        timeout_s: float | None = None,
        reconnect_timeout_s: float | None = None,
    ) -> dict[str, Any]:
        """Send a command and wait for its terminal reply, across reconnects."""
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        wait_down_s = (
            self.reconnect_timeout_s if reconnect_timeout_s is None else reconnect_timeout_s
        )
        with self._cond:
            if self._closed:
                raise LinkError("the EV3 link is closed")
            seq = self._next_seq
            self._next_seq += 1
            message = dict(command, seq=seq)
            self._pending[seq] = message
        try:
            self._send(message)  # if the link is down, the reconnect resends it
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
        backoff_s = self.backoff_initial_s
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
            backoff_s = min(2.0 * backoff_s, self.backoff_max_s)

    def _connect_once(self) -> None:
        sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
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
            welcome, leftover = _read_first_line(sock, self.connect_timeout_s)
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
        """Robot and sensor from the agent's calibration; a restarted agent starts its counts anew."""
        robot = welcome["robot"]
        self._robot = RobotGeometry(
            wheel_diameter_m=float(robot["wheel_diameter_m"]),
            axle_track_m=float(robot["axle_track_m"]),
            radius_m=float(robot.get("robot_radius_m", 0.07)),
            encoder_counts_per_rev=int(robot.get("counts_per_rev", 360)),
        )
        angles = tuple(math.radians(float(a)) for a in robot["turret_angles_deg"])
        self._sensor = make_sensor(str(robot["sensor"]), beam_angles_rad=angles).geometry
        agent_id = str(welcome["agent_id"])
        if agent_id != self._agent_id:
            if self._agent_id is not None:
                log.warning("the EV3 agent restarted; its counters start again")
            self._agent_id = agent_id
            self._last_aseq = 0
            start = self._odometry.pose if self._odometry is not None else Pose(0.0, 0.0, 0.0)
            self._odometry = WheelOdometry(
                self._robot.wheel_diameter_m,
                self._robot.axle_track_m,
                self._robot.encoder_counts_per_rev,
                start=start,
            )
        elif welcome.get("oldest_aseq", 0) > self._last_aseq + 1:
            self.telemetry_gaps += welcome["oldest_aseq"] - self._last_aseq - 1
            log.warning("the EV3 agent no longer holds all telemetry we missed")
        self.welcome = welcome

    def _drop(self, sock: socket.socket, reason: str) -> None:
        """Mark the link down (once per socket) and start reconnecting in the background."""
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
        backoff_s = self.backoff_initial_s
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
                backoff_s = min(2.0 * backoff_s, self.backoff_max_s)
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
            time.sleep(self.ping_interval_s)
            sock = self._sock
            if sock is None:
                continue
            if time.monotonic() - self._last_rx_s > self.liveness_timeout_s:
                self._drop(sock, "the agent stopped answering")
                continue
            self._send({"type": "ping"})

    # --- telemetry -----------------------------------------------------------------------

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
            self._dispatch(message)
            self._cond.notify_all()

    def _dispatch(self, message: dict[str, Any]) -> None:
        kind = message.get("type")
        if kind in ("odom", "done", "scan"):
            self._feed_counts(message)
        if "truth" in message:
            x, y, theta = message["truth"]
            self.last_truth = Pose(float(x), float(y), float(theta))
        if kind == "stopped":
            self.last_stop_reason = str(message.get("reason"))
        elif kind == "error" and "seq" not in message:
            log.warning("EV3 agent error: %s: %s", message.get("code"), message.get("message"))
        seq = message.get("seq")
        terminal = kind in ("done", "scan", "status") or (kind == "error" and seq is not None)
        if terminal and seq in self._pending:
            if kind == "scan" and self._odometry is not None:
                message["_odom"] = self._odometry.pose
            self._results[seq] = message

    def _feed_counts(self, message: dict[str, Any]) -> None:
        if self._odometry is None:
            return
        if message.get("type") == "scan":
            samples = message.get("counts", [])
        else:
            samples = [message["counts"]] if "counts" in message else []
        for left, right in samples:
            self._odometry.update(float(left), float(right))

    def _observation(self, reply: dict[str, Any]) -> Observation:
        values = reply.get("values", [])
        if len(values) != self._sensor.beam_count:
            raise LinkError(
                f"EV3 scan has {len(values)} readings, the turret was announced with "
                f"{self._sensor.beam_count}"
            )
        ranges_m = ranges_from_raw(values, str(reply.get("unit")))
        self.last_scan_raw = reply  # raw readings and turret angles, for calibrating the IR curve
        times = reply.get("times") or [reply.get("t", 0.0)]
        truth = reply.get("truth")
        return Observation(
            t=float(times[0]),
            odom=reply.get("_odom", Pose(0.0, 0.0, 0.0)),
            ranges_m=ranges_m,
            truth=Pose(*(float(v) for v in truth)) if truth is not None else None,
        )


def ranges_from_raw(values: list[float], unit: str) -> np.ndarray:
    """Metres (NaN: no return) from what the EV3 reports: IR proximity 0-100, or centimetres."""
    raw = np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
    if unit == "proximity":
        return np.asarray(distance_from_proximity(raw), dtype=np.float64)
    if unit == "cm":
        metres = raw / 100.0
        return np.where(metres >= ULTRASONIC_MAX_RANGE_M, np.nan, metres)
    raise LinkError(f"EV3 scan in unknown unit {unit!r}")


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
