"""The robot link to a real EV3 running ev3_agent/: what the agent's messages mean (docs/ev3_protocol.md).

The brick only drives and scans; everything else happens here, with the same
code as for the simulator: the encoder telemetry is integrated into odometry
with WheelOdometry sample by sample (so a move and a turn are never read as one
arc), raw IR proximity becomes metres through the EV3's calibration curve
(backend.ev3.sensors), and the sensor geometry comes from the turret angles the
agent reports. Getting the messages there and back, once each and across
dropped connections, is the AgentChannel's job (backend/links/agent_channel.py).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.ev3.sensors import (
    ULTRASONIC_MAX_RANGE_M,
    distance_from_proximity,
    ev3_sensor_geometry,
    ir_geometry,
)
from backend.links.agent_channel import (
    DEFAULT_AGENT_PORT,
    PROTOCOL_VERSION,
    AgentBusyError,
    AgentChannel,
    AgentRefusedError,
    AgentUnreachableError,
    AuthenticationError,
    ChannelTiming,
    IncompatibleAgentError,
    SocketAddress,
)
from backend.links.base import LinkError
from backend.slam.geometry import RobotGeometry, SensorGeometry
from backend.slam.observation import Observation
from backend.slam.odometry import WheelOdometry
from backend.slam.pose import Pose

__all__ = [
    "DEFAULT_AGENT_PORT",
    "PROTOCOL_VERSION",
    "AgentBusyError",
    "AgentRefusedError",
    "AgentUnreachableError",
    "AuthenticationError",
    "ChannelTiming",
    "EV3Link",
    "EV3Status",
    "IncompatibleAgentError",
    "SocketAddress",
    "ranges_from_raw",
]

ROBOT_FIELDS = ("wheel_diameter_m", "axle_track_m", "sensor", "turret_angles_deg")
"""What the welcome's ``robot`` (the agent's calibration) must hold."""

log = logging.getLogger(__name__)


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
        timing: ChannelTiming = ChannelTiming(),
        on_connection_change: Callable[[bool, str | None], None] | None = None,
        addresses: Sequence[SocketAddress] | None = None,
    ) -> None:
        """Connects at once (LinkError if the agent cannot be reached within
        ``timing.connect_timeout_s``).

        ``on_connection_change(connected, reason)`` is called from a background thread
        whenever the link goes down or comes back, so a session can pause and say why.
        ``addresses``: connect there, resolved and checked beforehand, not to ``host``.
        """
        self._odometry_lock = threading.Lock()  # fed on the channel's reader thread
        self._odometry: WheelOdometry | None = None  # one per agent lifetime, from welcome
        self._robot = RobotGeometry()  # replaced by the agent's calibration in welcome
        self._sensor: SensorGeometry = ir_geometry()
        self.last_stop_reason: str | None = None  # the agent stopped on its own: deadman, ...
        self.last_truth: Pose | None = None  # sim agents only
        self.bumps = 0  # moves that ended against a wall (the motors stalled)
        self.interrupted_count = 0  # commands cut short by a stop, a drop or the dead-man
        self.last_status: EV3Status | None = None
        self.last_scan_raw: dict[str, Any] | None = None
        self.channel: AgentChannel[Pose | None] = AgentChannel(
            host,
            port,
            token,
            on_welcome=self._adopt_welcome,
            on_message=self._take_message,
            on_connection_change=on_connection_change,
            client_id=client_id,
            timing=timing,
            addresses=addresses,
        )
        self.channel.connect()

    # --- RobotLink -----------------------------------------------------------------------

    @property
    def robot(self) -> RobotGeometry:
        return self._robot

    @property
    def sensor(self) -> SensorGeometry:
        return self._sensor

    @property
    def connected(self) -> bool:
        return self.channel.connected

    @property
    def last_error(self) -> str | None:
        return self.channel.last_error

    @property
    def robot_time_s(self) -> float | None:
        """A real robot keeps wall-clock time by itself: nothing for the session to pace."""
        return None

    def robot_report(self) -> dict[str, Any]:
        """Connection, reconnects and bumps; when connected, battery and devices (asks the agent).

        A failed ``status`` leaves battery and devices empty and says why in ``last_error``.
        """
        report: dict[str, Any] = {
            "connected": self.connected,
            "host": self.host,
            "port": self.port,
            "last_error": self.last_error,
            "last_stop_reason": self.last_stop_reason,
            "reconnect_count": self.reconnect_count,
            "bump_count": self.bumps,
            "battery_v": None,
            "devices": {},
            "hardware": None,
        }
        if self.connected:
            try:
                status = self.status()
            except LinkError as error:
                report["last_error"] = str(error)
            else:
                report.update(
                    battery_v=status.battery_v, devices=status.devices, hardware=status.hardware
                )
        return report

    def scan(self) -> Observation:
        for _ in range(3):  # a scan cut short by a drop is taken again, never half-used
            reply, odom = self.channel.request({"type": "scan"})
            if reply["type"] == "scan":
                return self._observation(reply, odom)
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
        if not self.connected:
            return
        with contextlib.suppress(LinkError):
            self.channel.request({"type": "stop"}, timeout_s=2.0, reconnect_timeout_s=0.0)

    def status(self) -> EV3Status:
        reply, _ = self.channel.request({"type": "status"}, timeout_s=5.0)
        if reply["type"] != "status":
            raise LinkError(f"EV3 status failed: {reply.get('message')}")
        self.last_status = EV3Status(
            battery_v=reply.get("battery_v"),
            devices=dict(reply.get("devices", {})),
            hardware=str(reply.get("hardware", "")),
        )
        return self.last_status

    def close(self) -> None:
        """Stop the motors and hang up for good: no reconnect, and the agent is free for
        another controller at once."""
        if self.channel.closed:
            return
        self.stop()
        self.channel.close()

    # --- the channel, as the dashboard and the tests see it ------------------------------

    @property
    def host(self) -> str:
        return self.channel.host

    @property
    def port(self) -> int:
        return self.channel.port

    @property
    def welcome(self) -> dict[str, Any]:
        """The agent's last welcome: its id, hardware, and the robot's calibration."""
        return self.channel.welcome

    @property
    def reconnect_count(self) -> int:
        return self.channel.reconnect_count

    @property
    def telemetry_gaps(self) -> int:
        """Telemetry messages the agent could no longer replay after a reconnect."""
        return self.channel.telemetry_gaps

    @property
    def odometry_pose(self) -> Pose:
        with self._odometry_lock:
            return self._odometry.pose if self._odometry is not None else Pose(0.0, 0.0, 0.0)

    # --- what the messages mean ----------------------------------------------------------

    def _motion(self, command: dict[str, Any]) -> None:
        reply, _ = self.channel.request(command)
        if reply["type"] == "error":
            if reply.get("code") == "cancelled":
                self.interrupted_count += 1
                return
            raise LinkError(f"EV3 {command['type']} failed: {reply.get('message')}")
        result = reply.get("result")
        if result == "stalled":
            self.bumps += 1
        elif result in ("cancelled", "timeout"):
            self.interrupted_count += 1

    def _adopt_welcome(self, welcome: dict[str, Any], new_agent: bool) -> None:
        """Robot and sensor from the agent's calibration; a new agent's counts start from zero,
        so odometry starts a new baseline where the robot stands."""
        self._robot, self._sensor = _calibration(welcome)
        if new_agent:
            with self._odometry_lock:
                start = self._odometry.pose if self._odometry is not None else Pose(0.0, 0.0, 0.0)
                self._odometry = WheelOdometry(
                    self._robot.wheel_diameter_m,
                    self._robot.axle_track_m,
                    self._robot.encoder_counts_per_rev,
                    start=start,
                )

    def _take_message(self, message: dict[str, Any]) -> Pose | None:
        """Act on one message from the agent; returns the odometry pose just after it."""
        kind = message.get("type")
        with self._odometry_lock:
            if kind in ("odom", "done", "scan"):
                self._feed_counts(message)
            pose = self._odometry.pose if self._odometry is not None else None
        if "truth" in message:
            x, y, theta = message["truth"]
            self.last_truth = Pose(float(x), float(y), float(theta))
        if kind == "stopped":
            self.last_stop_reason = str(message.get("reason"))
        elif kind == "error" and "seq" not in message:
            log.warning("EV3 agent error: %s: %s", message.get("code"), message.get("message"))
        return pose

    def _feed_counts(self, message: dict[str, Any]) -> None:
        if self._odometry is None:
            return
        if message.get("type") == "scan":
            samples = message.get("counts", [])
        else:
            samples = [message["counts"]] if "counts" in message else []
        for left, right in samples:
            self._odometry.update(float(left), float(right))

    def _observation(self, reply: dict[str, Any], odom: Pose | None) -> Observation:
        """A scan reply as an Observation, with the odometry pose taken when it arrived."""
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
            odom=odom if odom is not None else Pose(0.0, 0.0, 0.0),
            ranges_m=ranges_m,
            truth=Pose(*(float(v) for v in truth)) if truth is not None else None,
        )


def _calibration(welcome: dict[str, Any]) -> tuple[RobotGeometry, SensorGeometry]:
    """The robot and its sensor from the welcome; IncompatibleAgentError (not a KeyError,
    which would answer 500) when the agent sends less than this server needs."""
    robot = welcome.get("robot")
    if not isinstance(robot, dict):
        raise IncompatibleAgentError("welcome lacks robot (its calibration)")
    missing = [f"robot.{name}" for name in ROBOT_FIELDS if name not in robot]
    if missing:
        raise IncompatibleAgentError(f"welcome lacks {', '.join(missing)}")
    try:
        geometry = RobotGeometry(
            wheel_diameter_m=float(robot["wheel_diameter_m"]),
            axle_track_m=float(robot["axle_track_m"]),
            radius_m=float(robot.get("robot_radius_m", 0.07)),
            encoder_counts_per_rev=int(robot.get("counts_per_rev", 360)),
        )
        lengths_m = (geometry.wheel_diameter_m, geometry.axle_track_m, geometry.radius_m)
        if not all(math.isfinite(v) and v > 0 for v in lengths_m):
            raise ValueError(f"wheel, axle and radius must be positive lengths, not {lengths_m}")
        if geometry.encoder_counts_per_rev < 1:
            raise ValueError(f"counts_per_rev is {geometry.encoder_counts_per_rev}, not a count")
        angles = tuple(math.radians(float(a)) for a in robot["turret_angles_deg"])
        sensor = ev3_sensor_geometry(str(robot["sensor"]), angles)
    except (TypeError, ValueError, OverflowError) as error:
        raise IncompatibleAgentError(
            f"robot calibration is wrong ({error})",
            "correct the robot settings in the agent's configuration (ev3_agent/README.md)",
        ) from None
    return geometry, sensor


def ranges_from_raw(values: list[float], unit: str) -> np.ndarray:
    """Metres (NaN: no return) from what the EV3 reports: IR proximity 0-100, or centimetres."""
    raw = np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
    if unit == "proximity":
        return np.asarray(distance_from_proximity(raw), dtype=np.float64)
    if unit == "cm":
        metres = raw / 100.0
        return np.where(metres >= ULTRASONIC_MAX_RANGE_M, np.nan, metres)
    raise LinkError(f"EV3 scan in unknown unit {unit!r}")
