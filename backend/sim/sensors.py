"""Range sensor models: from the true distances along a sensor's rays to what the sensor reports.

Every model tells the simulator which rays to cast (``ray_angles_rad`` in the
robot frame, out to ``ray_max_range_m``) and reduces the true ranges of those
rays to one reading per beam with ``measure``: metres, NaN for "no return".
All randomness comes from the generator passed in, so the owner of the
generator (the virtual EV3) decides reproducibility.

The EV3 sensors' range limits, the IR calibration curve and their geometry are
the hardware's, not the simulator's: they live in backend.ev3.sensors, which the
link to a real EV3 imports too. Here are only the noise models on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from backend.ev3.sensors import (
    IR_CURVE_EXPONENT,
    IR_PROXIMITY_MAX,
    IR_RANGE_M,
    ULTRASONIC_MAX_RANGE_M,
    ULTRASONIC_MIN_RANGE_M,
    ULTRASONIC_NOISE_SD_M,
    distance_from_proximity,
    ir_geometry,
    ultrasonic_geometry,
)
from backend.slam.geometry import (
    EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD,
    TURRET_ANGLES_RAD,
    SensorGeometry,
)

# --- noise of the EV3 infrared sensor, proximity mode -----------------------------------------

IR_NOISE_NEAR_UNITS = 1.0
"""Standard deviation of the proximity noise close to the sensor, in proximity units."""
IR_NOISE_FAR_UNITS = 2.0
"""Standard deviation at full range; it grows linearly with the proximity in between."""
IR_OUTLIER_PROBABILITY = 0.015
"""Share of readings that are wrong (any value 0-100); the student project saw these on plastic
surfaces."""


# --- the turret that carries the sensor ---------------------------------------------------------


@dataclass(frozen=True)
class TurretTiming:
    """How long a turret scan takes: a medium motor steps the sensor through the beam angles,
    waits for each reading to settle, and then turns back (so the cable does not wind up)."""

    step_speed_deg_per_s: float = 180.0  # while stepping from one reading to the next
    settle_s: float = 0.05  # per reading: the motor stops and the sensor value settles
    return_speed_deg_per_s: float = 360.0  # the way back to the start angle

    def scan_duration_s(self, beam_angles_rad: tuple[float, ...]) -> float:
        """Duration of one scan over these angles (36 readings at 10 degrees: about 4.7 s)."""
        if not beam_angles_rad:
            return 0.0
        travel_deg = math.degrees(max(beam_angles_rad) - min(beam_angles_rad))
        return (
            len(beam_angles_rad) * self.settle_s
            + travel_deg / self.step_speed_deg_per_s
            + travel_deg / self.return_speed_deg_per_s
        )


# --- the models ---------------------------------------------------------------------------------


class RangeSensor(Protocol):
    """What the virtual EV3 needs from a sensor model."""

    @property
    def geometry(self) -> SensorGeometry: ...

    @property
    def ray_angles_rad(self) -> np.ndarray:
        """Angles (robot frame) of the rays to cast, in the order ``measure`` expects them."""
        ...

    @property
    def ray_max_range_m(self) -> float:
        """How far to cast the rays; beyond it a ray counts as hitting nothing (inf)."""
        ...

    @property
    def scan_duration_s(self) -> float:
        """How long one full scan takes; the robot stands still meanwhile."""
        ...

    def measure(self, true_ranges_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One reading per beam, in metres, NaN for no return, from the rays' true ranges."""
        ...


@dataclass(frozen=True)
class InfraredProximitySensor:
    """The EV3 IR sensor in proximity mode on the student project's turret: 36 readings at 10 degrees.

    Per beam: noise-free proximity from the calibration curve, plus Gaussian noise
    (IR_NOISE_NEAR_UNITS growing to IR_NOISE_FAR_UNITS at full range), a wrong value
    with ``outlier_probability``, rounded to an integer 0-100; 100 is "no return".
    """

    beam_angles_rad: tuple[float, ...] = TURRET_ANGLES_RAD
    outlier_probability: float = IR_OUTLIER_PROBABILITY
    noise_near_units: float = IR_NOISE_NEAR_UNITS
    noise_far_units: float = IR_NOISE_FAR_UNITS
    offset_m: tuple[float, float] = (0.0, 0.0)  # turret axis in the robot frame
    turret: TurretTiming = field(default_factory=TurretTiming)

    @property
    def geometry(self) -> SensorGeometry:
        return ir_geometry(self.beam_angles_rad, self.offset_m)

    @property
    def ray_angles_rad(self) -> np.ndarray:
        return np.asarray(self.beam_angles_rad, dtype=np.float64)

    @property
    def ray_max_range_m(self) -> float:
        # A little beyond full scale, so noise can pull a wall just out of range into view.
        return IR_RANGE_M + 0.10

    @property
    def scan_duration_s(self) -> float:
        return self.turret.scan_duration_s(tuple(self.beam_angles_rad))

    def read_proximity(self, true_ranges_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The raw readings the EV3 reports: integer proximity 0-100 per beam."""
        d = np.asarray(true_ranges_m, dtype=np.float64)
        # Unclipped curve, so a wall slightly out of range reads 100-ish and noise decides.
        ratio = np.where(np.isnan(d), np.inf, np.maximum(d, 0.0)) / IR_RANGE_M
        clean = IR_PROXIMITY_MAX * ratio**IR_CURVE_EXPONENT
        sd = self.noise_near_units + (self.noise_far_units - self.noise_near_units) * np.clip(
            clean / IR_PROXIMITY_MAX, 0.0, 1.0
        )
        noise = rng.standard_normal(d.shape)
        outlier = rng.random(d.shape) < self.outlier_probability
        wrong_value = rng.integers(0, IR_PROXIMITY_MAX + 1, size=d.shape)
        noisy = np.where(outlier, wrong_value, clean + sd * noise)
        return np.clip(np.rint(noisy), 0, IR_PROXIMITY_MAX).astype(np.int64)

    def measure(self, true_ranges_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return distance_from_proximity(self.read_proximity(true_ranges_m, rng))


@dataclass(frozen=True)
class UltrasonicSensor:
    """The EV3 ultrasonic sensor on the turret: a wide beam that reports the nearest echo.

    Each beam is ``sub_rays`` rays spread over +-``cone_half_angle_rad``; the reading is
    the nearest of them plus Gaussian noise, rounded to whole centimetres. Nothing
    within 2.55 m, or a lost echo (``dropout_probability``: a wall hit at a glancing
    angle reflects the sound away), is no return; closer than 5 cm reads 5 cm.
    """

    beam_angles_rad: tuple[float, ...] = TURRET_ANGLES_RAD
    cone_half_angle_rad: float = EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD
    sub_rays: int = 7
    noise_sd_m: float = ULTRASONIC_NOISE_SD_M
    dropout_probability: float = 0.01
    offset_m: tuple[float, float] = (0.0, 0.0)
    turret: TurretTiming = field(default_factory=TurretTiming)

    def __post_init__(self) -> None:
        if self.sub_rays < 1:
            raise ValueError("UltrasonicSensor needs at least one sub-ray per beam")

    @property
    def geometry(self) -> SensorGeometry:
        return ultrasonic_geometry(
            self.beam_angles_rad, self.noise_sd_m, self.offset_m, self.cone_half_angle_rad
        )

    @property
    def ray_angles_rad(self) -> np.ndarray:
        """Beam-major: the sub-rays of beam 0, then of beam 1, ..."""
        spread = np.linspace(-self.cone_half_angle_rad, self.cone_half_angle_rad, self.sub_rays)
        if self.sub_rays == 1:
            spread = np.zeros(1)
        beams = np.asarray(self.beam_angles_rad, dtype=np.float64)
        return (beams[:, None] + spread[None, :]).ravel()

    @property
    def ray_max_range_m(self) -> float:
        return ULTRASONIC_MAX_RANGE_M + 0.05

    @property
    def scan_duration_s(self) -> float:
        return self.turret.scan_duration_s(tuple(self.beam_angles_rad))

    def measure(self, true_ranges_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        rays = np.asarray(true_ranges_m, dtype=np.float64).reshape(-1, self.sub_rays)
        nearest = np.fmin.reduce(rays, axis=1)  # fmin: a NaN ray does not hide the others
        noisy = nearest + self.noise_sd_m * rng.standard_normal(nearest.shape)
        lost = rng.random(nearest.shape) < self.dropout_probability
        centimetres = np.rint(np.maximum(noisy, ULTRASONIC_MIN_RANGE_M) * 100.0) / 100.0
        no_return = lost | ~(centimetres <= ULTRASONIC_MAX_RANGE_M)  # also catches NaN, inf
        return np.where(no_return, np.nan, centimetres)


@dataclass(frozen=True)
class Lidar:
    """A generic scanning range finder: any beam count, field of view and range.

    Beams are evenly spaced; a full circle starts straight ahead, a partial field
    of view is centred on it. Reading = true range + Gaussian noise; no return
    beyond ``max_range_m``, below ``min_range_m`` or with ``dropout_probability``.
    """

    beam_count: int = 360
    max_range_m: float = 8.0
    noise_sd_m: float = 0.01
    fov_rad: float = 2.0 * math.pi
    min_range_m: float = 0.0
    dropout_probability: float = 0.0
    scan_duration_s: float = 0.1  # a 10 Hz spinning lidar
    offset_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.beam_count < 1:
            raise ValueError("Lidar needs at least one beam")
        if not self.max_range_m > self.min_range_m >= 0.0:
            raise ValueError("Lidar needs 0 <= min_range_m < max_range_m")
        if not 0.0 < self.fov_rad <= 2.0 * math.pi:
            raise ValueError("Lidar fov_rad must be in (0, 2*pi]")

    @property
    def beam_angles_rad(self) -> tuple[float, ...]:
        if math.isclose(self.fov_rad, 2.0 * math.pi):
            angles = np.arange(self.beam_count) * (2.0 * math.pi / self.beam_count)
        elif self.beam_count == 1:
            angles = np.zeros(1)
        else:
            angles = np.linspace(-self.fov_rad / 2.0, self.fov_rad / 2.0, self.beam_count)
        return tuple(float(a) for a in angles)

    @property
    def geometry(self) -> SensorGeometry:
        return SensorGeometry(
            kind="lidar",
            beam_angles_rad=self.beam_angles_rad,
            max_range_m=self.max_range_m,
            min_range_m=self.min_range_m,
            noise_sd_m=self.noise_sd_m,
            offset_m=self.offset_m,
        )

    @property
    def ray_angles_rad(self) -> np.ndarray:
        return np.asarray(self.beam_angles_rad, dtype=np.float64)

    @property
    def ray_max_range_m(self) -> float:
        return self.max_range_m + 4.0 * self.noise_sd_m

    def measure(self, true_ranges_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        d = np.asarray(true_ranges_m, dtype=np.float64)
        noisy = d + self.noise_sd_m * rng.standard_normal(d.shape)
        lost = rng.random(d.shape) < self.dropout_probability
        in_range = (noisy >= self.min_range_m) & (noisy <= self.max_range_m)
        return np.where(in_range & ~lost, noisy, np.nan)


SENSOR_KINDS: dict[str, type[Any]] = {
    "ir": InfraredProximitySensor,
    "ultrasonic": UltrasonicSensor,
    "lidar": Lidar,
}


def make_sensor(kind: str, **options: Any) -> RangeSensor:
    """Build a sensor model by name ("ir", "ultrasonic", "lidar"), as the CLI and service do."""
    try:
        cls = SENSOR_KINDS[kind]
    except KeyError:
        known = ", ".join(sorted(SENSOR_KINDS))
        raise ValueError(f"unknown sensor kind {kind!r}; known kinds: {known}") from None
    try:
        sensor: RangeSensor = cls(**options)
    except TypeError as error:
        raise ValueError(f"bad options for the {kind!r} sensor: {error}") from None
    return sensor
