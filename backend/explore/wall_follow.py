"""The student project's five-phase exploration routine, as a policy that keeps a wall on its right.

1. scan;  2. turn to the nearest wall and approach it to about 15 cm;
3. turn left, so the wall is on the right;
4. follow the wall: turn left when the front is closer than about 15 cm, turn
   right when the right side opens up (an outer corner or a doorway);
5. stop at the time or step limit.

Beyond the student project, the follower steers along the wall it sees (a line fitted to
the right-hand returns) so that it neither drifts into the wall nor away from
it, and it goes back to phase 1 when it has lost the wall.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from backend.explore.actions import Action, Move, Rotate
from backend.explore.scan_view import ScanView
from backend.explore.slam_view import SlamView
from backend.slam.geometry import SensorGeometry
from backend.slam.observation import Observation

QUARTER_TURN_RAD = math.pi / 2


class Phase(enum.Enum):
    FIND_WALL = "find wall"
    APPROACH = "approach"
    FOLLOW = "follow"
    DONE = "done"


class WallFollowPolicy:
    """Right-hand wall following with the student project's thresholds; see the module docstring."""

    needs_map = False  # it reacts to each scan alone

    def __init__(
        self,
        sensor: SensorGeometry,
        *,
        robot_radius_m: float = 0.07,
        wall_distance_m: float = 0.15,
        step_m: float = 0.08,
        open_side_m: float = 0.35,
        steer_gain: float = 0.5,
        steer_deadband_rad: float = math.radians(5.0),
        time_limit_s: float | None = None,
    ) -> None:
        self.sensor = sensor
        self.robot_radius_m = robot_radius_m
        self.wall_distance_m = wall_distance_m
        self.step_m = step_m
        self.open_side_m = min(open_side_m, 0.9 * sensor.max_range_m)
        # Half of the measured error, and none below 5°: the wall's angle from 36 noisy IR
        # returns is good to a few degrees, and correcting all of it every step zig-zagged
        # (6.4° of steering per step, 65 % of steps; now 3.9° and 42 %, same SLAM accuracy).
        self.steer_gain = steer_gain
        self.steer_deadband_rad = steer_deadband_rad
        self.time_limit_s = time_limit_s
        self.phase = Phase.FIND_WALL
        self._start_t: float | None = None
        self._right_turns_in_a_row = 0

    def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
        if self._start_t is None:
            self._start_t = observation.t
        if self.time_limit_s is not None and observation.t - self._start_t >= self.time_limit_s:
            self.phase = Phase.DONE
        if self.phase is Phase.DONE:
            return None
        view = ScanView(self.sensor, observation)
        if self.phase is Phase.FIND_WALL:
            return self._find_wall(view)
        if self.phase is Phase.APPROACH:
            return self._approach(view)
        return self._follow(view)

    # Phases 1 and 2: scan, turn to the nearest wall, approach it.
    def _find_wall(self, view: ScanView) -> list[Action]:
        nearest = view.nearest()
        if nearest is None:  # nothing in range: wander straight on, turning away from obstacles
            return self._forward(view)
        bearing_rad, _ = nearest
        self.phase = Phase.APPROACH
        return [Rotate(bearing_rad)] if abs(bearing_rad) > math.radians(5) else []

    def _approach(self, view: ScanView) -> list[Action]:
        front_m = view.front_clearance_m(self.robot_radius_m)
        if math.isinf(front_m):
            self.phase = Phase.FIND_WALL
            return self._find_wall(view)
        if front_m > self.wall_distance_m + 0.01:
            return [Move(min(self.step_m, front_m - self.wall_distance_m))]
        # Phase 3: turn left so that the wall is on the right.
        self.phase = Phase.FOLLOW
        self._right_turns_in_a_row = 0
        return [Rotate(QUARTER_TURN_RAD)]

    # Phase 4: follow the wall on the right.
    def _follow(self, view: ScanView) -> list[Action]:
        front_m = view.front_clearance_m(self.robot_radius_m + 0.02)
        if front_m < self.wall_distance_m + 0.02:
            actions: list[Action] = []
            if front_m < self.robot_radius_m + 0.03:  # too close to turn freely: back off first
                actions.append(Move(-0.03))
            self._right_turns_in_a_row = 0
            return [*actions, Rotate(QUARTER_TURN_RAD)]

        right_m = view.side_distances_m(-110, -70)
        open_beams = np.isnan(right_m) | (right_m > self.open_side_m)
        if right_m.size and np.count_nonzero(open_beams) >= max(1, right_m.size - 1):
            return self._turn_into_opening(front_m)

        self._right_turns_in_a_row = 0
        return [*self._steer(view, right_m), Move(self._safe_step(front_m))]

    def _turn_into_opening(self, front_m: float) -> list[Action]:
        """The right side opened up: clear the wall's end, turn right, and enter the opening."""
        self._right_turns_in_a_row += 1
        if self._right_turns_in_a_row > 4:  # circled in open space: the wall is lost
            self.phase = Phase.FIND_WALL
            self._right_turns_in_a_row = 0
            return [Rotate(QUARTER_TURN_RAD)]
        clear_m = min(0.05, max(0.0, front_m - self.wall_distance_m))
        actions: list[Action] = [Move(clear_m)] if clear_m > 0.005 else []
        return [*actions, Rotate(-QUARTER_TURN_RAD), Move(self.step_m)]

    def _steer(self, view: ScanView, right_m: np.ndarray) -> list[Action]:
        """Turn to run parallel to the wall on the right, nudged towards the wanted distance."""
        wall_angle = view.wall_angle_rad(-140, -40, max_distance_m=2.5 * self.open_side_m)
        finite = right_m[np.isfinite(right_m)]
        if wall_angle is None or finite.size == 0:
            return []
        error_m = float(np.median(finite)) - self.wall_distance_m
        correction = self.steer_gain * (wall_angle - math.atan2(error_m, 0.3))
        correction = max(-math.radians(25), min(math.radians(25), correction))
        return [Rotate(correction)] if abs(correction) > self.steer_deadband_rad else []

    def _forward(self, view: ScanView) -> list[Action]:
        front_m = view.front_clearance_m(self.robot_radius_m + 0.02)
        if front_m < self.wall_distance_m + 0.02:
            return [Rotate(QUARTER_TURN_RAD)]
        return [Move(self._safe_step(front_m))]

    def _safe_step(self, front_m: float) -> float:
        return max(0.0, min(self.step_m, front_m - self.wall_distance_m))
