"""Loop closure: the filter's path, corrected where the robot came back to a mapped place.

The particle filter closes a loop only if one of its particles is near the truth when
the robot returns; with the EV3's short IR range the drift by then (20-25 cm in the
loops world) can exceed the whole particle cloud, and the place gets drawn twice. So,
as graph SLAM does after its front end (Probabilistic Robotics, ch. 11; Cartographer's
global optimisation), the final path is re-estimated as a pose graph:

1. **sequential edges** between consecutive scans: the filter's own relative motion,
   with the information of the odometry motion model (``OdometryMotionModel.covariance``)
   times ``sequential_weight``, since the filter's local motion is better than the
   encoders' (it was matched to the walls);
2. **loop-closure edges**: the path is cut into submaps of ``submap_scans`` scans, and
   each submap is matched (``correlative_matching``) against the few earlier,
   non-adjacent submaps nearest to it, in a window wide enough for the drift of a loop
   the filter missed; a match that lands most of its points on the earlier submap is an
   edge, robust so that a wrong one cannot drag the path far (``pose_graph``);
3. the graph is optimised by Gauss-Newton (``pose_graph.optimise``).

Long runs are optimised over keyframes (every k-th scan, at most ``max_nodes``), the
scans between them moving with their keyframe. Measured in docs/slam_tuning.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from backend.slam.correlative_matching import PointField, SearchWindow, correlative_match
from backend.slam.geometry import SensorGeometry, beam_endpoints, returned_beams
from backend.slam.motion_model import OdometryMotionModel, decompose
from backend.slam.pose import Pose, compose_rows, relative_rows
from backend.slam.pose_graph import PoseGraph, optimise

WIDE_SEARCH = SearchWindow(
    xy_m=0.3, theta_rad=math.radians(8.0), xy_step_m=0.02, theta_step_rad=math.radians(1.0)
)


@dataclass(frozen=True)
class LoopClosureSettings:
    """Parameters of the loop closure; the defaults were measured on the simulated EV3."""

    submap_scans: int = 15  # scans per submap (about a metre of wall following)
    loop_radius_m: float = 1.0  # submaps whose centres are this close may be the same place
    candidates: int = 3  # earlier submaps tried per submap, the nearest first
    min_overlap: float = 0.6  # share of a submap's points that must land on the earlier one
    min_submap_points: int = 80
    resolution_m: float = 0.01
    sigma_m: float = 0.015
    gain: float = 0.2  # tempering of the match scores, as the filter's likelihood_gain
    # Wide enough for the 20-25 cm of drift of a loop the filter failed to close.
    search: SearchWindow = field(default_factory=lambda: WIDE_SEARCH)
    # Added to each match's covariance: what the submaps' own errors add to the match.
    loop_floor_sd: tuple[float, float, float] = (0.005, 0.005, math.radians(0.3))
    odometry_floor_sd: tuple[float, float, float] = (0.001, 0.001, math.radians(0.1))
    # The filter's local motion against the encoders' noise: 4 against the measured noise (loops
    # 3.12 -> 2.63 cm); the engine's doubled heading noise makes that 16 (the same or better on
    # every world, docs/slam_tuning.md).
    sequential_weight: float = 16.0
    max_nodes: int = 600  # keyframes beyond this: the dense solve grows with their cube


def _place(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    x = pose[0] + c * points[:, 0] - s * points[:, 1]
    y = pose[1] + s * points[:, 0] + c * points[:, 1]
    return np.column_stack([x, y])


class LoopCloser:
    """Builds and optimises the pose graph of one run; see the module docstring."""

    def __init__(
        self,
        sensor: SensorGeometry,
        motion: OdometryMotionModel,
        settings: LoopClosureSettings | None = None,
    ) -> None:
        self.sensor = sensor
        self.motion = motion
        self.settings = settings or LoopClosureSettings()
        self.loops_closed = 0  # loop-closure edges of the last call

    def close_loops(
        self, path: np.ndarray, odometry: np.ndarray, scans: list[np.ndarray]
    ) -> np.ndarray:
        """The corrected path ``(K, 3)`` from the filter's ``path``, the odometry poses at the
        same scans ``(K, 3)`` and the scans' ranges; pose 0 (the start pose) stays."""
        path = np.asarray(path, dtype=np.float64)
        odometry = np.asarray(odometry, dtype=np.float64)
        if path.shape != odometry.shape or path.shape[0] != len(scans):
            raise ValueError("path, odometry and scans must have one row per scan")
        k = path.shape[0]
        self.loops_closed = 0
        if k < 3:
            return path.copy()
        stride = max(1, math.ceil(k / self.settings.max_nodes))
        keys = np.arange(0, k, stride)
        nodes = path[keys]
        graph = PoseGraph()
        self._add_sequential_edges(graph, nodes, odometry, keys)
        self._add_loop_edges(graph, nodes, [self._scan_points(scans[i]) for i in keys])
        if self.loops_closed == 0:
            return path.copy()
        nodes = optimise(nodes, graph)
        owner = np.arange(k) // stride  # every scan moves with the keyframe before it
        return compose_rows(nodes[owner], relative_rows(path[keys][owner], path))

    def _scan_points(self, ranges: np.ndarray) -> np.ndarray:
        """End points of the returned beams in the robot frame, ``(P, 2)``."""
        ranges = np.asarray(ranges, dtype=np.float64)
        hit = returned_beams(ranges, self.sensor)
        angles = np.asarray(self.sensor.beam_angles_rad)[hit]
        ex, ey = beam_endpoints(np.zeros((1, 3)), self.sensor, ranges[hit], angles)
        return np.column_stack([ex[0], ey[0]])

    def _add_sequential_edges(
        self, graph: PoseGraph, nodes: np.ndarray, odometry: np.ndarray, keys: np.ndarray
    ) -> None:
        """Consecutive keyframes: the filter's motion between them, with the odometry's
        information (the covariance of several steps is the sum of theirs)."""
        floor = np.diag(np.square(self.settings.odometry_floor_sd))
        for n in range(keys.size - 1):
            covariance = np.zeros((3, 3))
            for step in range(int(keys[n]), int(keys[n + 1])):
                delta = decompose(Pose(*odometry[step]), Pose(*odometry[step + 1]))
                covariance += self.motion.covariance(delta) + floor
            information = np.linalg.inv(covariance) * self.settings.sequential_weight
            graph.add(n, n + 1, relative_rows(nodes[n], nodes[n + 1]), information)

    def _add_loop_edges(
        self, graph: PoseGraph, nodes: np.ndarray, points: list[np.ndarray]
    ) -> None:
        """Each submap against the nearest earlier, non-adjacent submaps."""
        s = self.settings
        submaps = []
        for first in range(0, nodes.shape[0], s.submap_scans):
            members = range(first, min(nodes.shape[0], first + s.submap_scans))
            local = np.concatenate(
                [_place(relative_rows(nodes[first], nodes[m]), points[m]) for m in members]
            )
            centre = (
                _place(nodes[first], local.mean(axis=0, keepdims=True))[0]
                if len(local)
                else nodes[first, :2]
            )
            submaps.append((first, local, centre))
        fields: dict[int, PointField] = {}
        floor = np.diag(np.square(s.loop_floor_sd))
        for b, (first_b, local_b, centre_b) in enumerate(submaps):
            if len(local_b) < s.min_submap_points:
                continue
            earlier = [
                (math.dist(centre_a, centre_b), a)
                for a, (_, local_a, centre_a) in enumerate(submaps[: max(0, b - 1)])
                if len(local_a) >= s.min_submap_points
            ]
            for distance_m, a in sorted(earlier)[: s.candidates]:
                if distance_m > s.loop_radius_m:
                    break
                first_a, local_a, _ = submaps[a]
                if a not in fields:
                    fields[a] = PointField(local_a, s.resolution_m, s.sigma_m)
                guess = relative_rows(nodes[first_a], nodes[first_b])
                match = correlative_match(fields[a], local_b, guess, s.search, s.gain)
                if match.overlap < s.min_overlap or match.at_edge:
                    continue
                information = np.linalg.inv(match.covariance + floor)
                graph.add(first_a, first_b, match.pose, information, robust=True)
                self.loops_closed += 1
