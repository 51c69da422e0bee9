"""Scan matching as a better proposal (GMapping; Grisetti, Stachniss, Burgard 2007).

With a laser's hundreds of precise beams the measurement likelihood is far
narrower than the odometry motion model, so almost every particle drawn from
the motion model lands where the scan fits badly and gets a negligible weight.
GMapping's remedy is to move each sampled pose uphill on the likelihood of
the scan in that particle's own map before weighting it.

The search is GMapping's simple hill climb: try a step along ±x, ±y and ±theta;
move to the best neighbour if it scores better, otherwise halve the steps;
stop after a fixed number of rounds. All particles climb at once, each in its
own map, so a round is one likelihood evaluation of particles x 6 poses.

At the EV3's 36 beams the feasibility prototype found it costs 8x and does not help, so
the engine enables it (``scan_match_iterations``) only for laser logs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.slam.geometry import SensorGeometry
from backend.slam.likelihood_field import LikelihoodField
from backend.slam.pose import wrap_angles
from backend.slam.tile_map import TiledMaps

_MOVES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)


@dataclass(frozen=True)
class ScanMatcher:
    """Hill climbing on the likelihood field, from each particle's sampled pose."""

    field: LikelihoodField
    iterations: int  # rounds of hill climbing
    step_xy_m: float = 0.05  # first step along x and y; halved when no neighbour is better
    step_theta_rad: float = 0.03  # first step in heading

    def refine(
        self,
        maps: TiledMaps,
        map_ids: np.ndarray,
        poses: np.ndarray,
        ranges_m: np.ndarray,
        sensor: SensorGeometry,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return improved poses ``(N, 3)`` and their log-likelihoods ``(N,)``."""
        n = poses.shape[0]
        current = poses.copy()
        beams = self.field.scored_beams(ranges_m, sensor)  # the same in every round
        score = self.field.log_likelihood(maps, map_ids, current, ranges_m, sensor, beams)
        steps = np.tile([self.step_xy_m, self.step_xy_m, self.step_theta_rad], (n, 1))
        ids = np.repeat(np.asarray(map_ids), len(_MOVES))
        for _ in range(self.iterations):
            candidates = current[:, None, :] + _MOVES[None, :, :] * steps[:, None, :]
            scores = self.field.log_likelihood(
                maps, ids, candidates.reshape(-1, 3), ranges_m, sensor, beams
            ).reshape(n, len(_MOVES))
            best = np.argmax(scores, axis=1)
            best_score = scores[np.arange(n), best]
            better = best_score > score
            current[better] = candidates[better, best[better]]
            score[better] = best_score[better]
            steps[~better] *= 0.5
        current[:, 2] = wrap_angles(current[:, 2])
        return current, score
