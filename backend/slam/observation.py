"""One step of a run, as every source of observations delivers it and the SLAM engine takes it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.slam.pose import Pose


@dataclass(frozen=True)
class Observation:
    """The odometry pose at time ``t`` and the scan taken there.

    ``ranges_m`` is a float64 array aligned with the sensor's beam angles; NaN
    means the beam saw nothing within range (``null`` in the log).
    ``truth`` is the true pose, known only in the simulator.
    """

    t: float
    odom: Pose
    ranges_m: np.ndarray
    truth: Pose | None = None
