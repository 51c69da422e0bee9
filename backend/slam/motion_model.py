"""The odometry motion model (Probabilistic Robotics, ch. 5.4), sampled for all particles at once.

Odometry from the wheel encoders says the robot went from ``a`` to ``b`` in
the odometry frame. The model explains that relative motion as a first
rotation, a translation and a second rotation,

    rot1 = atan2(b.y - a.y, b.x - a.x) - a.theta
    trans = |b - a|
    rot2 = b.theta - a.theta - rot1,

and perturbs each with zero-mean Gaussian noise whose variance grows with the
motion (Thrun's Table 5.6, variance form):

    var(rot1)  = alpha1 · rot1² + alpha2 · trans²
    var(trans) = alpha3 · trans² + alpha4 · (rot1² + rot2²)
    var(rot2)  = alpha1 · rot2² + alpha2 · trans².

So sqrt(alpha3) is the relative error of a straight drive (0.02 = 2 %),
sqrt(alpha1) the relative error of a turn, sqrt(alpha2) radians of heading
error per metre, sqrt(alpha4) metres of distance error per radian turned.

Driving backwards would read as "turn by π, drive, turn back by π", and the
turn noise would swamp everything; as usual such a motion is decomposed as a
negative translation instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.slam.pose import Pose, wrap_angle, wrap_angles

_STILL_M = 1e-9


@dataclass(frozen=True)
class OdometryDelta:
    """Relative motion between two odometry poses, as rotation, translation, rotation."""

    rot1: float
    trans: float
    rot2: float


def decompose(a: Pose, b: Pose) -> OdometryDelta:
    """Express the odometry motion a → b as (rot1, trans, rot2); backwards moves get trans < 0."""
    dx, dy = b.x - a.x, b.y - a.y
    trans = float(np.hypot(dx, dy))
    if trans < _STILL_M:
        return OdometryDelta(0.0, 0.0, wrap_angle(b.theta - a.theta))
    rot1 = wrap_angle(float(np.arctan2(dy, dx)) - a.theta)
    if abs(rot1) > np.pi / 2:  # moving backwards
        rot1 = wrap_angle(rot1 + np.pi)
        trans = -trans
    rot2 = wrap_angle(b.theta - a.theta - rot1)
    return OdometryDelta(rot1, trans, rot2)


@dataclass(frozen=True)
class OdometryMotionModel:
    """Thrun's four noise parameters, as variances; the defaults are the EV3's (SlamSettings)."""

    alpha_rot_from_rot: float = 0.04**2  # alpha1: 4 % error of a turn
    alpha_rot_from_trans: float = 0.066**2  # alpha2, rad² per m²: 0.066 rad per metre driven
    alpha_trans_from_trans: float = 0.02**2  # alpha3: 2 % error of a straight drive
    alpha_trans_from_rot: float = 0.001**2  # alpha4, m² per rad²: 1 mm per radian turned

    def variances(self, delta: OdometryDelta) -> tuple[float, float, float]:
        """The analytic variances of (rot1, trans, rot2) for one motion."""
        a1, a2 = self.alpha_rot_from_rot, self.alpha_rot_from_trans
        a3, a4 = self.alpha_trans_from_trans, self.alpha_trans_from_rot
        r1, t, r2 = delta.rot1, delta.trans, delta.rot2
        return (
            a1 * r1 * r1 + a2 * t * t,
            a3 * t * t + a4 * (r1 * r1 + r2 * r2),
            a1 * r2 * r2 + a2 * t * t,
        )

    def covariance(self, delta: OdometryDelta) -> np.ndarray:
        """Covariance (3, 3) of the motion as a relative pose (x, y, theta in the start frame),
        to first order: the (rot1, trans, rot2) variances carried through the motion's
        Jacobian. The pose graph's odometry edges use it."""
        var_r1, var_t, var_r2 = self.variances(delta)
        c, s = np.cos(delta.rot1), np.sin(delta.rot1)
        jacobian = np.array(
            [[-delta.trans * s, c, 0.0], [delta.trans * c, s, 0.0], [1.0, 0.0, 1.0]]
        )
        return jacobian @ np.diag([var_r1, var_t, var_r2]) @ jacobian.T

    def sample(
        self, poses: np.ndarray, delta: OdometryDelta, rng: np.random.Generator
    ) -> np.ndarray:
        """Move every pose in ``poses`` (N, 3) by a noisy copy of ``delta``; returns a new array."""
        n = poses.shape[0]
        var_r1, var_t, var_r2 = self.variances(delta)
        noise = rng.standard_normal((3, n))
        rot1 = delta.rot1 + np.sqrt(var_r1) * noise[0]
        trans = delta.trans + np.sqrt(var_t) * noise[1]
        rot2 = delta.rot2 + np.sqrt(var_r2) * noise[2]
        heading = poses[:, 2] + rot1
        moved = np.empty_like(poses)
        moved[:, 0] = poses[:, 0] + trans * np.cos(heading)
        moved[:, 1] = poses[:, 1] + trans * np.sin(heading)
        moved[:, 2] = wrap_angles(heading + rot2)
        return moved
