"""Correlative scan matching (Olson, "Real-time correlative scan matching", ICRA 2009).

To measure where a scan (or a small submap) lies on a local map, every pose in
a small window around a guess is tried: the points are placed at that pose and
scored on a likelihood field of the local map,

    score(pose) = gain · sum over points of log(exp(-d² / 2 sigma²) + z_rand),

with d the distance from a point to the nearest map point. The best pose is the
match; treating ``exp(score)`` over the window as a posterior gives its
covariance, which is what a pose-graph edge needs (a match along a featureless
corridor comes out long in that direction and short across it). An exhaustive
search cannot be caught in a local optimum, which matters for the EV3's 36 noisy
beams, where hill climbing does badly (see ``scan_matcher``).

The field is truncated like the filter's: distances are only known within a few
sigma of a map point (each map point stamps a small patch of squared distances),
beyond that a point scores z_rand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SearchWindow:
    """The poses tried around the guess: a grid in x, y and theta."""

    xy_m: float = 0.05
    theta_rad: float = math.radians(4.0)
    xy_step_m: float = 0.01
    theta_step_rad: float = math.radians(0.5)

    def offsets(self) -> tuple[np.ndarray, np.ndarray]:
        n_xy = round(self.xy_m / self.xy_step_m)
        n_theta = round(self.theta_rad / self.theta_step_rad)
        return (
            np.arange(-n_xy, n_xy + 1) * self.xy_step_m,
            np.arange(-n_theta, n_theta + 1) * self.theta_step_rad,
        )


@dataclass(frozen=True)
class Match:
    """The best pose of the points in the map's frame, with its covariance and quality."""

    pose: np.ndarray  # (3,) x, y, theta
    covariance: np.ndarray  # (3, 3), from the score surface over the window
    overlap: float  # share of the points within ``near_m`` of a map point at the best pose
    at_edge: bool  # the best pose is on the window's border: the true one may lie outside


class PointField:
    """The truncated likelihood field of a set of 2-D points, on a grid around them."""

    def __init__(
        self,
        points_m: np.ndarray,
        resolution_m: float = 0.01,
        sigma_m: float = 0.015,
        reach_cells: int = 4,
        z_rand: float = 0.05,
    ) -> None:
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        if points.shape[0] == 0:
            raise ValueError("a point field needs at least one point")
        self.resolution_m = resolution_m
        self.sigma_m = sigma_m
        self.z_rand = z_rand
        pad = (reach_cells + 2) * resolution_m
        self.origin_m = points.min(axis=0) - pad
        size = np.ceil((points.max(axis=0) + pad - self.origin_m) / resolution_m).astype(int) + 1
        self.distance2_m2 = np.full((size[1], size[0]), np.inf)
        cells = np.unique(np.floor((points - self.origin_m) / resolution_m).astype(int), axis=0)
        # Every point's cell stamps the squared distances of a patch of cells around it.
        offsets = np.arange(-reach_cells, reach_cells + 1)
        grid_x, grid_y = np.meshgrid(offsets, offsets)
        ox, oy = grid_x.ravel(), grid_y.ravel()
        patch2 = (ox * ox + oy * oy) * resolution_m**2
        keep = patch2 <= (reach_cells * resolution_m) ** 2
        cols = (cells[:, 0:1] + ox[keep]).ravel()
        rows = (cells[:, 1:2] + oy[keep]).ravel()
        np.minimum.at(self.distance2_m2, (rows, cols), np.tile(patch2[keep], cells.shape[0]))
        self.log_likelihood_grid = np.log(np.exp(-self.distance2_m2 / (2.0 * sigma_m**2)) + z_rand)

    def _index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cols = np.floor((x - self.origin_m[0]) / self.resolution_m).astype(np.int64)
        rows = np.floor((y - self.origin_m[1]) / self.resolution_m).astype(np.int64)
        h, w = self.distance2_m2.shape
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        return np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1), inside

    def log_likelihood(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Per point: log(exp(-d²/2 sigma²) + z_rand), log z_rand outside the grid."""
        rows, cols, inside = self._index(x, y)
        return np.where(inside, self.log_likelihood_grid[rows, cols], math.log(self.z_rand))

    def distance2_m2_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Squared distance to the nearest point, inf beyond the field's reach."""
        rows, cols, inside = self._index(x, y)
        return np.where(inside, self.distance2_m2[rows, cols], np.inf)


def correlative_match(
    field: PointField,
    points_m: np.ndarray,
    guess: np.ndarray,
    window: SearchWindow | None = None,
    gain: float = 0.5,
    near_m: float = 0.03,
) -> Match:
    """Place ``points_m`` (P, 2, in their own frame) on ``field`` near the pose ``guess``.

    ``gain`` tempers the score as the filter's likelihood gain does (the points are
    not independent); it sets how wide the covariance comes out."""
    window = window or SearchWindow()
    points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    guess = np.asarray(guess, dtype=np.float64)
    xy_offsets, theta_offsets = window.offsets()
    thetas = guess[2] + theta_offsets
    c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
    rx = c * points[:, 0] - s * points[:, 1]  # (T, P): the points turned by every theta
    ry = s * points[:, 0] + c * points[:, 1]
    # (X, Y, P) per theta: every shift of the window, every point (one theta at a time, so
    # that a wide window over a submap stays a few megabytes).
    score = np.empty((thetas.size, xy_offsets.size, xy_offsets.size))
    for t in range(thetas.size):
        x = guess[0] + xy_offsets[:, None, None] + rx[t][None, None, :]
        y = guess[1] + xy_offsets[None, :, None] + ry[t][None, None, :]
        score[t] = gain * field.log_likelihood(x, y).sum(axis=-1)
    best = np.unravel_index(int(np.argmax(score)), score.shape)
    weight = np.exp(score - score[best])
    weight /= weight.sum()
    t_grid, x_grid, y_grid = np.meshgrid(theta_offsets, xy_offsets, xy_offsets, indexing="ij")
    offsets = np.column_stack([x_grid.ravel(), y_grid.ravel(), t_grid.ravel()])
    best_offset = np.array(
        [xy_offsets[best[1]], xy_offsets[best[2]], theta_offsets[best[0]]], dtype=np.float64
    )
    spread = offsets - best_offset
    # Covariance about the best pose, plus the grid's own quantisation (a uniform cell).
    covariance = (spread * weight.ravel()[:, None]).T @ spread + np.diag(
        [window.xy_step_m**2 / 12.0, window.xy_step_m**2 / 12.0, window.theta_step_rad**2 / 12.0]
    )
    pose = guess + best_offset
    pose[2] = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
    bx = pose[0] + math.cos(pose[2]) * points[:, 0] - math.sin(pose[2]) * points[:, 1]
    by = pose[1] + math.sin(pose[2]) * points[:, 0] + math.cos(pose[2]) * points[:, 1]
    overlap = float(np.mean(field.distance2_m2_at(bx, by) <= near_m**2)) if len(points) else 0.0
    at_edge = (
        best[0] in (0, theta_offsets.size - 1)
        or best[1] in (0, xy_offsets.size - 1)
        or best[2] in (0, xy_offsets.size - 1)
    )
    return Match(pose=pose, covariance=covariance, overlap=overlap, at_edge=bool(at_edge))
