"""The virtual EV3: two driven wheels with tacho encoders, a range sensor, a disc that bumps walls.

This is the hardware only, as the real brick presents it: commands in (wheel
speeds for a duration, MoveTank-style moves and turns, scans), raw readings out
(integer tacho counts, sensor readings) plus the true pose that only a
simulator knows. Nothing here integrates odometry; the robot link does that
from the encoder counts, exactly as it will for the real EV3.

Noise model (see :class:`DriveNoise`): per command, each wheel's real travel
differs from what its tacho counted by a random factor (slip), the heading
drifts by a random rate per metre driven, and optionally the true wheel
diameters and axle track differ from the nominal ones the commands are computed
with. The encoders count the commanded wheel rotation exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from backend.sim.raycast import RayCaster
from backend.sim.sensors import InfraredProximitySensor, RangeSensor
from backend.sim.world import World, distance_to_squares_m
from backend.slam.geometry import RobotGeometry
from backend.slam.pose import Pose, wrap_angle

MAX_SUBSTEP_M = 0.005
"""Longest wheel travel per integration substep: the disc cannot jump through a thin wall."""
MAX_SUBSTEP_RAD = math.radians(1.0)
"""Largest heading change per integration substep."""
CONTACT_BISECTIONS = 20
"""Halvings of the colliding substep to find where the disc first touches the wall (~5 nm)."""


@dataclass(frozen=True)
class DriveNoise:
    """How the real motion differs from the commanded one, for an EV3 on a smooth table.

    Drawn once per drive command, so the result does not depend on the substep size.
    Each wheel's true travel is its commanded travel times (1 + e + e_wheel): e ~
    N(0, slip_sd) is shared by both wheels (distance and turn angle off by a few
    percent), e_wheel ~ N(0, wheel_slip_sd) is each wheel's own (it bends straight
    moves: with a 12 cm axle track even a small difference turns the robot). On top,
    the heading drifts at N(0, heading_drift_sd_rad_per_m) radians per metre of wheel
    travel (the mean of both wheels' absolute travel, so turns on the spot drift too).
    The scales are a systematic calibration error: true wheel diameter or axle track
    over the nominal RobotGeometry value; 1.0, perfectly calibrated, is the default.

    With the defaults (1 sd) a 1 m move ends about 2 cm off in distance and 1.8 degrees
    (1.5 cm sideways) off in heading, and a 90 degree turn is about 1.8 degrees off.
    """

    slip_sd: float = 0.02
    wheel_slip_sd: float = 0.002
    heading_drift_sd_rad_per_m: float = 0.02
    left_wheel_diameter_scale: float = 1.0
    right_wheel_diameter_scale: float = 1.0
    axle_track_scale: float = 1.0

    @classmethod
    def none(cls) -> DriveNoise:
        """No noise at all: the true motion is exactly the commanded one (for exact tests)."""
        return cls(slip_sd=0.0, wheel_slip_sd=0.0, heading_drift_sd_rad_per_m=0.0)


class _DiscCollider:
    """Answers "would the robot disc at (x, y) overlap a wall cell?" exactly, and cheaply.

    A distance transform of free space gives, per cell, a lower bound on the clearance
    to the nearest wall; only when that bound is below the radius are the nearby wall
    squares checked one by one. Touching (distance == radius) is not overlapping.
    """

    def __init__(self, world: World, radius_m: float) -> None:
        self._world = world
        self._radius_m = float(radius_m)
        self._rows, self._cols = world.rows, world.cols
        res = world.resolution_m
        # A ring of wall around the image: the outside is solid (World.is_wall).
        self._walls = np.pad(np.asarray(world.occupied, dtype=bool), 1, constant_values=True)
        centre_distance_m = ndimage.distance_transform_edt(~self._walls) * res
        # Any point of the cell is within res/sqrt(2) of its centre, any point of the wall
        # square within res/sqrt(2) of that centre: subtract both for a safe lower bound.
        self._clearance_lower_bound_m = centre_distance_m - res * math.sqrt(2.0)
        self._window_cells = math.ceil(self._radius_m / res) + 1

    def overlaps(self, x_m: float, y_m: float) -> bool:
        world = self._world
        res = world.resolution_m
        col = math.floor((x_m - world.origin[0]) / res)
        row = self._rows - 1 - math.floor((y_m - world.origin[1]) / res)
        if not (0 <= row < self._rows and 0 <= col < self._cols):
            return True  # the centre is outside the image, which is all wall
        r, c = row + 1, col + 1  # indices into the padded grid
        if self._clearance_lower_bound_m[r, c] >= self._radius_m:
            return False
        w = self._window_cells
        r0, c0 = max(r - w, 0), max(c - w, 0)
        window = self._walls[r0 : r + w + 1, c0 : c + w + 1]
        wall_rows, wall_cols = np.nonzero(window)
        if wall_rows.size == 0:
            return False
        # Lower-left corners of those wall squares, in world metres (padded index - 1).
        x_lo = world.origin[0] + (wall_cols + c0 - 1) * res
        y_lo = world.origin[1] + (self._rows - (wall_rows + r0)) * res
        return bool(np.any(distance_to_squares_m(x_m, y_m, x_lo, y_lo, res) < self._radius_m))


class VirtualEV3:
    """A simulated EV3: MoveTank drive with tacho encoders, a range sensor, walls it bumps into.

    ``time_s`` advances with every command: by the full duration of a drive, or only
    up to the moment of contact when the robot bumps (the motors stall and the
    command ends there, as MoveTank's blocking calls return on a stall); by the
    sensor's ``scan_duration_s`` for a scan.
    """

    def __init__(
        self,
        world: World,
        *,
        robot: RobotGeometry | None = None,
        sensor: RangeSensor | None = None,
        noise: DriveNoise | None = None,
        seed: int = 0,
        start: Pose | None = None,
    ) -> None:
        """Defaults: RobotGeometry(), InfraredProximitySensor(), DriveNoise(), world.start."""
        self.world = world
        self.robot = robot if robot is not None else RobotGeometry()
        self.sensor: RangeSensor = sensor if sensor is not None else InfraredProximitySensor()
        self.noise = noise if noise is not None else DriveNoise()
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._caster = RayCaster(world)
        self._collider = _DiscCollider(world, self.robot.radius_m)
        pose = start if start is not None else world.start
        pose = Pose(float(pose.x), float(pose.y), wrap_angle(float(pose.theta)))
        if self._collider.overlaps(pose.x, pose.y):
            raise ValueError(
                f"start pose ({pose.x:.3f}, {pose.y:.3f}) puts the robot (radius "
                f"{self.robot.radius_m} m) into a wall of world {world.name!r}"
            )
        self._pose = pose
        self._time_s = 0.0
        self._wheel_deg = [0.0, 0.0]  # commanded wheel rotation so far: left, right
        self._bumped = False

    # --- state ---------------------------------------------------------------------------------

    @property
    def true_pose(self) -> Pose:
        return self._pose

    @property
    def time_s(self) -> float:
        return self._time_s

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """Tacho counts (left, right): whole degrees of wheel rotation, as the EV3 reports."""
        left, right = self._wheel_deg
        return math.floor(left + 0.5), math.floor(right + 0.5)

    @property
    def bumped(self) -> bool:
        """Whether the last drive, move or rotate ended against a wall."""
        return self._bumped

    # --- driving -------------------------------------------------------------------------------

    def drive(self, left_deg_per_s: float, right_deg_per_s: float, duration_s: float) -> bool:
        """Run both wheels at these speeds for ``duration_s`` (like MoveTank.on_for_seconds).

        Returns whether the robot bumped into a wall; it then stops where the disc
        first touches the wall and the rest of the command is dropped.
        """
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s must be finite and >= 0, not {duration_s}")
        if not (math.isfinite(left_deg_per_s) and math.isfinite(right_deg_per_s)):
            raise ValueError("wheel speeds must be finite")
        robot, noise = self.robot, self.noise
        left_deg = float(left_deg_per_s) * float(duration_s)
        right_deg = float(right_deg_per_s) * float(duration_s)

        # Per-command noise: always the same four draws, whatever the noise settings.
        shared, own_left, own_right, drift = (float(z) for z in self._rng.standard_normal(4))
        slip_left = noise.slip_sd * shared + noise.wheel_slip_sd * own_left
        slip_right = noise.slip_sd * shared + noise.wheel_slip_sd * own_right
        drift_rad_per_m = noise.heading_drift_sd_rad_per_m * drift
        metres_per_deg = math.pi * robot.wheel_diameter_m / 360.0
        true_left_m = left_deg * metres_per_deg * noise.left_wheel_diameter_scale * (1 + slip_left)
        true_right_m = (
            right_deg * metres_per_deg * noise.right_wheel_diameter_scale * (1 + slip_right)
        )
        true_track_m = robot.axle_track_m * noise.axle_track_scale
        turn_rad = (true_right_m - true_left_m) / true_track_m
        turn_rad += drift_rad_per_m * (abs(true_left_m) + abs(true_right_m)) / 2.0

        substep_m = min(MAX_SUBSTEP_M, 0.5 * self.world.resolution_m)
        n = max(
            1,
            math.ceil(max(abs(true_left_m), abs(true_right_m)) / substep_m),
            math.ceil(abs(turn_rad) / MAX_SUBSTEP_RAD),
        )
        step_forward_m = (true_left_m + true_right_m) / 2.0 / n
        step_turn_rad = turn_rad / n
        # On the spot the disc cannot run into anything; only slip noise moves its centre,
        # and a wall would simply hold it in place. So a turn never bumps.
        turning_on_spot = left_deg == -right_deg

        self._bumped = False
        driven = 1.0  # fraction of the command carried out
        pose = self._pose
        for i in range(n):
            moved = _advance(pose, step_forward_m, step_turn_rad, 1.0)
            if not self._collider.overlaps(moved.x, moved.y):
                pose = moved
                continue
            if turning_on_spot:
                pose = Pose(pose.x, pose.y, moved.theta)
                continue
            free, blocked = 0.0, 1.0
            for _ in range(CONTACT_BISECTIONS):
                middle = (free + blocked) / 2.0
                trial = _advance(pose, step_forward_m, step_turn_rad, middle)
                if self._collider.overlaps(trial.x, trial.y):
                    blocked = middle
                else:
                    free = middle
            pose = _advance(pose, step_forward_m, step_turn_rad, free)
            driven = (i + free) / n
            self._bumped = True
            break

        self._pose = pose
        self._wheel_deg[0] += left_deg * driven
        self._wheel_deg[1] += right_deg * driven
        self._time_s += duration_s * driven
        return self._bumped

    def move(self, distance_m: float, speed_m_per_s: float = 0.1) -> bool:
        """Drive straight by ``distance_m`` (negative: backwards); returns whether it bumped.

        Both wheels turn distance / (pi * wheel diameter) * 360 degrees at the same
        speed, as MoveTank.on_for_degrees does.
        """
        if not speed_m_per_s > 0.0:
            raise ValueError(f"speed_m_per_s must be positive, not {speed_m_per_s}")
        wheel_deg_per_s = math.copysign(
            speed_m_per_s / (math.pi * self.robot.wheel_diameter_m) * 360.0, distance_m
        )
        return self.drive(wheel_deg_per_s, wheel_deg_per_s, abs(distance_m) / speed_m_per_s)

    def rotate(self, angle_rad: float, speed_rad_per_s: float = 1.0) -> bool:
        """Turn on the spot by ``angle_rad`` (counter-clockwise positive), wheels opposite.

        Each wheel travels angle * axle_track / 2; returns whether it bumped (never, on
        the spot: see :meth:`drive`).
        """
        if not speed_rad_per_s > 0.0:
            raise ValueError(f"speed_rad_per_s must be positive, not {speed_rad_per_s}")
        wheel_deg_per_s = math.copysign(
            speed_rad_per_s
            * self.robot.axle_track_m
            / 2.0
            / (math.pi * self.robot.wheel_diameter_m)
            * 360.0,
            angle_rad,
        )
        return self.drive(-wheel_deg_per_s, wheel_deg_per_s, abs(angle_rad) / speed_rad_per_s)

    # --- sensing -------------------------------------------------------------------------------

    def true_ranges(self) -> np.ndarray:
        """Noise-free distances along the sensor's rays from where it stands (inf: no wall)."""
        x, y, theta = self._pose
        ox, oy = self.sensor.geometry.offset_m
        sensor_x = x + math.cos(theta) * ox - math.sin(theta) * oy
        sensor_y = y + math.sin(theta) * ox + math.cos(theta) * oy
        return self._caster.cast_rays(
            sensor_x, sensor_y, theta + self.sensor.ray_angles_rad, self.sensor.ray_max_range_m
        )

    def scan(self) -> np.ndarray:
        """One full scan at the current true pose: metres per beam, NaN for no return.

        The robot stands still while the turret turns; time advances by the sensor's
        ``scan_duration_s`` (about 4.7 s for the IR turret, 0.1 s for the lidar).
        """
        readings = self.sensor.measure(self.true_ranges(), self._rng)
        self._time_s += self.sensor.scan_duration_s
        return readings


def _advance(pose: Pose, forward_m: float, turn_rad: float, fraction: float) -> Pose:
    """The pose after ``fraction`` of a substep that drives ``forward_m`` of arc while turning
    ``turn_rad``: exact for a circular arc (the chord is at the mean heading, sinc-shortened)."""
    forward = forward_m * fraction
    half_turn = turn_rad * fraction / 2.0
    chord = forward * (math.sin(half_turn) / half_turn if abs(half_turn) > 1e-9 else 1.0)
    heading = pose.theta + half_turn
    return Pose(
        pose.x + chord * math.cos(heading),
        pose.y + chord * math.sin(heading),
        wrap_angle(pose.theta + 2.0 * half_turn),
    )
