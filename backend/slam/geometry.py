"""What every layer agrees on about the robot: where its range sensor looks and how it drives.

The log header carries both (docs/formats.md), the simulator is built from them and
the SLAM engine reads the sensor part. Lengths in metres, angles in radians in
the robot frame (x forward, y left). The beam geometry at the end (where the
sensor sits and where its beams end, for many poses at once) is what the
measurement model, the mapping and the wall fit share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.slam.kernels import beams as beam_kernels

TURRET_ANGLES_RAD: tuple[float, ...] = tuple(math.radians(10.0 * i) for i in range(36))
"""The student project's scan: 36 readings at 10 degree steps, turret angle 0 looking forward."""
EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD = math.radians(15.0)
"""Half the opening of the EV3 ultrasonic sensor's beam: it hears echoes within about 30 degrees."""


@dataclass(frozen=True)
class SensorGeometry:
    """A range sensor as SLAM needs to know it."""

    kind: str  # "ir", "ultrasonic", "lidar", or a log's own sensor name
    beam_angles_rad: tuple[float, ...]
    max_range_m: float
    min_range_m: float = 0.0
    noise_sd_m: float = 0.01
    offset_m: tuple[float, float] = (0.0, 0.0)  # sensor position in the robot frame
    # Half the opening of a cone sensor (the ultrasonic one): a reading is the nearest
    # surface anywhere within +- this of the beam's axis (cone_model). 0: a ray (IR, laser).
    cone_half_angle_rad: float = 0.0

    @property
    def beam_count(self) -> int:
        return len(self.beam_angles_rad)

    @property
    def is_cone(self) -> bool:
        return self.cone_half_angle_rad > 0.0

    def to_header(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "beam_angles": list(self.beam_angles_rad),
            "max_range": self.max_range_m,
            "min_range": self.min_range_m,
            "noise_sd": self.noise_sd_m,
            "offset": list(self.offset_m),
            "cone_half_angle": self.cone_half_angle_rad,
        }

    @classmethod
    def from_header(cls, data: dict[str, Any]) -> SensorGeometry:
        """Build from a log header's ``sensor`` object; raises KeyError/TypeError/ValueError."""
        angles = tuple(float(a) for a in data["beam_angles"])
        if not angles:
            raise ValueError("sensor.beam_angles is empty")
        max_range = float(data["max_range"])
        if not max_range > 0:
            raise ValueError("sensor.max_range must be positive")
        offset = data.get("offset", [0.0, 0.0])
        # Logs written before the header said so: the EV3 ultrasonic sensor's cone.
        default_cone = (
            EV3_ULTRASONIC_CONE_HALF_ANGLE_RAD if data.get("kind") == "ultrasonic" else 0.0
        )
        cone = float(data.get("cone_half_angle", default_cone))
        if not 0.0 <= cone < math.pi / 2:
            raise ValueError(
                f"sensor.cone_half_angle must be 0 (a ray) or a half-opening in radians below "
                f"pi/2, not {cone}"
            )
        return cls(
            kind=str(data.get("kind", "unknown")),
            beam_angles_rad=angles,
            max_range_m=max_range,
            min_range_m=float(data.get("min_range", 0.0)),
            noise_sd_m=float(data.get("noise_sd", 0.01)),
            offset_m=(float(offset[0]), float(offset[1])),
            cone_half_angle_rad=cone,
        )


@dataclass(frozen=True)
class RobotGeometry:
    """A differential-drive robot; the default is the student project's EV3 (education-set
    tyres)."""

    wheel_diameter_m: float = 0.056
    axle_track_m: float = 0.12
    radius_m: float = 0.07  # footprint as a disc, for collisions and start-pose clearance
    encoder_counts_per_rev: int = 360  # EV3 tacho: one count per degree

    def to_header(self) -> dict[str, Any]:
        return {
            "wheel_diameter": self.wheel_diameter_m,
            "axle_track": self.axle_track_m,
            "radius": self.radius_m,
            "encoder_counts_per_rev": self.encoder_counts_per_rev,
        }

    @classmethod
    def from_header(cls, data: dict[str, Any]) -> RobotGeometry:
        defaults = cls()
        return cls(
            wheel_diameter_m=float(data.get("wheel_diameter", defaults.wheel_diameter_m)),
            axle_track_m=float(data.get("axle_track", defaults.axle_track_m)),
            radius_m=float(data.get("radius", defaults.radius_m)),
            encoder_counts_per_rev=int(
                data.get("encoder_counts_per_rev", defaults.encoder_counts_per_rev)
            ),
        )


# ------------------------------------------------------------- beam geometry


def sensor_origins(poses: np.ndarray, sensor: SensorGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame position of the sensor for robot poses ``(N, 3)``; arrays of shape (N,)."""
    ox, oy = sensor.offset_m
    cos_t, sin_t = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return poses[:, 0] + cos_t * ox - sin_t * oy, poses[:, 1] + sin_t * ox + cos_t * oy


def beam_endpoints(
    poses: np.ndarray, sensor: SensorGeometry, ranges_m: np.ndarray, beam_angles_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Endpoints ``(N, B)`` of beams of ``ranges_m`` (B,) from each of ``poses`` (N, 3): the
    sensor's position plus the range along the beam's map-frame angle (a compiled loop,
    ``kernels.beams``)."""
    ox, oy = sensor.offset_m
    return beam_kernels.endpoints(
        np.ascontiguousarray(poses, dtype=np.float64),
        float(ox),
        float(oy),
        np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1),
        np.ascontiguousarray(beam_angles_rad, dtype=np.float64).reshape(-1),
    )


def returned_beams(ranges_m: np.ndarray, sensor: SensorGeometry) -> np.ndarray:
    """Mask of beams with a usable return (not NaN, within [min_range, max_range))."""
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(ranges_m)
            & (ranges_m >= sensor.min_range_m)
            & (ranges_m < sensor.max_range_m)
        )
