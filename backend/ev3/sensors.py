"""The EV3's range sensors as the hardware has them: range limits, the IR calibration curve, geometry.

Below both the simulator (backend.sim.sensors models these sensors, noise
included) and the link to a real EV3 (backend.links.ev3_link turns the raw
readings into metres): one curve and one set of limits, so simulated and real
scans mean the same. Imports only numpy and backend.slam.geometry.
"""

from __future__ import annotations

import numpy as np

from backend.slam.geometry import (
    EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD,
    TURRET_ANGLES_RAD,
    SensorGeometry,
)

# --- the infrared sensor in proximity mode -----------------------------------------------------

IR_RANGE_M = 0.70
"""Distance at which the EV3 IR sensor's proximity reaches 100 (LEGO: 100 is about 70 cm)."""
IR_PROXIMITY_MAX = 100
"""Full scale of the proximity reading; a reading of 100 means "nothing in range"."""
IR_CURVE_EXPONENT = 0.7
"""Shape of the calibration curve p = 100 * (d / IR_RANGE_M) ** IR_CURVE_EXPONENT. Below 1 the
curve is concave: fine resolution up close (about 0.5 cm per unit at 10 cm), coarse far away
(about 1 cm per unit at 70 cm), as the reflected-intensity sensor behaves. Fit this and
IR_RANGE_M to measurements of the real sensor (ev3_agent/README.md says how)."""
IR_NOISE_SD_M = 0.01
"""Typical range noise SLAM assumes for the IR sensor: about 1.5 units at about 1 cm per unit."""


def proximity_from_distance(distance_m: np.ndarray | float) -> np.ndarray:
    """The IR calibration curve: noise-free proximity (float, 0-100) for a distance in metres.

    Monotone increasing, saturating at 100 from IR_RANGE_M on; inf and NaN give 100.
    """
    d = np.asarray(distance_m, dtype=np.float64)
    ratio = np.clip(np.where(np.isnan(d), np.inf, d) / IR_RANGE_M, 0.0, 1.0)
    return IR_PROXIMITY_MAX * ratio**IR_CURVE_EXPONENT


def distance_from_proximity(proximity: np.ndarray | float) -> np.ndarray:
    """Inverse of the calibration curve: metres for a proximity reading, NaN for 100 (no return).

    Exact inverse of :func:`proximity_from_distance` below 100; negative readings count as 0.
    """
    p = np.asarray(proximity, dtype=np.float64)
    ratio = np.clip(p, 0.0, IR_PROXIMITY_MAX) / IR_PROXIMITY_MAX
    distance = IR_RANGE_M * ratio ** (1.0 / IR_CURVE_EXPONENT)
    return np.where(np.isnan(p) | (p >= IR_PROXIMITY_MAX), np.nan, distance)


# --- the ultrasonic sensor ---------------------------------------------------------------------

ULTRASONIC_MIN_RANGE_M = 0.05
"""Closer than this the EV3 ultrasonic sensor still reports 5 cm."""
ULTRASONIC_MAX_RANGE_M = 2.55
"""The EV3 ultrasonic sensor reports 255 cm when it hears no echo."""
ULTRASONIC_NOISE_SD_M = 0.01
"""Typical range noise of the ultrasonic sensor."""


# --- what SLAM needs to know of each ------------------------------------------------------------


def ir_geometry(
    beam_angles_rad: tuple[float, ...] = TURRET_ANGLES_RAD,
    offset_m: tuple[float, float] = (0.0, 0.0),
) -> SensorGeometry:
    """The IR sensor on a turret that reads at ``beam_angles_rad`` (robot frame)."""
    return SensorGeometry(
        kind="ir",
        beam_angles_rad=tuple(beam_angles_rad),
        max_range_m=IR_RANGE_M,
        min_range_m=0.0,
        noise_sd_m=IR_NOISE_SD_M,
        offset_m=offset_m,
    )


def ultrasonic_geometry(
    beam_angles_rad: tuple[float, ...] = TURRET_ANGLES_RAD,
    noise_sd_m: float = ULTRASONIC_NOISE_SD_M,
    offset_m: tuple[float, float] = (0.0, 0.0),
    cone_half_angle_rad: float = EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD,
) -> SensorGeometry:
    """The ultrasonic sensor on a turret that reads at ``beam_angles_rad`` (robot frame): a
    cone, each reading the nearest echo within ``cone_half_angle_rad`` of the axis."""
    return SensorGeometry(
        kind="ultrasonic",
        beam_angles_rad=tuple(beam_angles_rad),
        max_range_m=ULTRASONIC_MAX_RANGE_M,
        min_range_m=ULTRASONIC_MIN_RANGE_M,
        noise_sd_m=noise_sd_m,
        offset_m=offset_m,
        cone_half_angle_rad=cone_half_angle_rad,
    )


EV3_SENSOR_KINDS = ("ir", "ultrasonic")
"""The range sensors an EV3 turret can carry, as the agent names them (ev3_agent/agent_config.py)."""


def ev3_sensor_geometry(kind: str, beam_angles_rad: tuple[float, ...]) -> SensorGeometry:
    """The geometry of the sensor an EV3 agent announces; ValueError for a kind it cannot have."""
    if kind == "ir":
        return ir_geometry(beam_angles_rad)
    if kind == "ultrasonic":
        return ultrasonic_geometry(beam_angles_rad)
    known = ", ".join(EV3_SENSOR_KINDS)
    raise ValueError(f"an EV3 has no range sensor {kind!r}; known kinds: {known}")
