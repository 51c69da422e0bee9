"""Walls at right angles: the heading from the directions of the walls a scan sees.

A 36-beam IR scan fixes the robot's heading to about 1-2 degrees against the map,
no better than the encoders do over a quarter turn, so heading errors pile up from
turn to turn until the robot comes back to a place it has mapped (docs/slam_tuning.md).
But the walls of a room, and of every maze built of boards or bricks, meet at right
angles (the "Manhattan world"; Harati and Siegwart's Orthogonal SLAM, 2007, uses it
for robots with few, short beams). Then every straight wall in a scan says what the
heading is, modulo 90 degrees, against walls seen long ago and far away, and the
heading error stays bounded instead of growing.

1. :func:`wall_segments` splits a scan's end points, in beam order, into runs of
   neighbours, splits each run where it bends, and fits a line to each piece, with
   the standard deviation of the line's angle.
2. :class:`WallDirections` keeps, for every particle, the dominant wall direction of
   its own map: a sum of unit vectors at four times each wall's map-frame angle (four
   times, so that walls at 0, 90, 180 and 270 degrees all add up).
3. A particle's weight is multiplied by how well the walls in the new scan, turned by
   its heading, line up with its dominant direction: a von Mises density in four times
   the angle, mixed with a flat outlier term so that a wall at an odd angle (a
   diagonal board, a chair leg) costs a bounded amount and is not averaged in.
4. Where too few walls fit (a hexagonal hall, curved walls), the prior scales itself
   down to nothing (:meth:`WallDirections.confidence`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from backend.slam.geometry import SensorGeometry, beam_endpoints, returned_beams
from backend.slam.kernels import walls as wall_kernels


@dataclass(frozen=True)
class WallSegments:
    """Straight pieces of wall in one scan, in the robot frame."""

    angle_rad: np.ndarray  # (S,) direction of each line, in [0, pi)
    angle_sd_rad: np.ndarray  # (S,) standard deviation of that direction

    def __len__(self) -> int:
        return int(self.angle_rad.size)


@dataclass(frozen=True)
class SegmentSettings:
    """How a scan is cut into straight walls; defaults for the EV3's IR turret at 1 cm."""

    max_gap_m: float = 0.2  # neighbouring end points further apart belong to different walls
    split_m: float = 0.025  # a run bends where a point is further than this from its chord
    min_points: int = 4
    min_length_m: float = 0.15
    min_angle_sd_rad: float = math.radians(0.5)  # never trust a fitted angle beyond this


def wall_segments(
    ranges_m: np.ndarray, sensor: SensorGeometry, settings: SegmentSettings | None = None
) -> WallSegments:
    """Fit straight walls to a scan: runs of neighbouring returns, split where they bend
    (:func:`wall_segments_numpy`, in one compiled pass: ``kernels.walls``)."""
    s = settings if settings is not None else SegmentSettings()
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    order, sorted_angles, wraps = _beam_order(sensor)
    hit = returned_beams(ranges_m, sensor)[order]
    ox, oy = sensor.offset_m
    angle, angle_sd = wall_kernels.wall_segments(
        ranges_m[order], sorted_angles, hit, float(ox), float(oy), wraps,
        float(s.max_gap_m), float(s.split_m), int(s.min_points), float(s.min_length_m),
        float(s.min_angle_sd_rad), float(sensor.noise_sd_m),
    )  # fmt: skip
    return WallSegments(angle, angle_sd)


def wall_segments_numpy(
    ranges_m: np.ndarray, sensor: SensorGeometry, settings: SegmentSettings | None = None
) -> WallSegments:
    """:func:`wall_segments` in numpy and Python (the reference the tests compare it with)."""
    s = settings if settings is not None else SegmentSettings()
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    order, sorted_angles, wraps = _beam_order(sensor)
    hit = returned_beams(ranges_m, sensor)[order]
    ex, ey = beam_endpoints(np.zeros((1, 3)), sensor, ranges_m[order], sorted_angles)
    points = np.column_stack([ex[0], ey[0]])
    found_angle: list[float] = []
    found_sd: list[float] = []
    for run in _runs(points, hit, wraps, s.max_gap_m):
        for piece in _split(points[run], s.split_m):
            fitted = _fit_line(piece, sensor.noise_sd_m, s)
            if fitted is not None:
                found_angle.append(fitted[0])
                found_sd.append(fitted[1])
    return WallSegments(np.array(found_angle), np.array(found_sd))


@functools.lru_cache(maxsize=16)
def _beam_order(sensor: SensorGeometry) -> tuple[np.ndarray, np.ndarray, bool]:
    """The beams in order of angle, their angles, and whether the last beam is the first one's
    neighbour (a full turn of evenly spaced beams); once per sensor."""
    angles = np.asarray(sensor.beam_angles_rad, dtype=np.float64)
    order = np.argsort(np.mod(angles, 2 * math.pi))
    sorted_angles = np.mod(angles, 2 * math.pi)[order]
    wraps = False
    if sorted_angles.size >= 3:
        closing = sorted_angles[0] + 2 * math.pi - sorted_angles[-1]
        wraps = bool(closing <= 1.5 * float(np.median(np.diff(sorted_angles))))
    return order, sorted_angles, wraps


def _runs(points: np.ndarray, hit: np.ndarray, wraps: bool, max_gap_m: float) -> list[np.ndarray]:
    """Index arrays of consecutive returned beams whose end points are close neighbours."""
    n = len(points)
    nxt = np.roll(np.arange(n), -1)
    gap = np.hypot(*(points[nxt] - points).T)
    linked = hit & hit[nxt] & (gap <= max_gap_m)  # beam i and beam i + 1 are on one wall
    if not wraps:
        linked[-1] = False
    if linked.all():
        return [np.arange(n)]
    # Start at a break so that a run across the wrap-around stays whole.
    start = int(np.flatnonzero(~linked)[0]) + 1
    runs: list[np.ndarray] = []
    current: list[int] = []
    for k in range(n):
        i = (start + k) % n
        if not hit[i]:
            continue
        current.append(i)
        if not linked[i]:
            runs.append(np.array(current))
            current = []
    if current:
        runs.append(np.array(current))
    return runs


def _split(points: np.ndarray, split_m: float) -> list[np.ndarray]:
    """Split-and-merge's split: cut at the point furthest from the chord while it is too far."""
    if len(points) < 3:
        return [points]
    chord = points[-1] - points[0]
    length = math.hypot(*chord)
    if length == 0.0:
        return [points]
    normal = np.array([-chord[1], chord[0]]) / length
    distance = np.abs((points - points[0]) @ normal)
    worst = int(np.argmax(distance))
    if distance[worst] <= split_m or worst in (0, len(points) - 1):
        return [points]
    return _split(points[: worst + 1], split_m) + _split(points[worst:], split_m)


def _fit_line(
    points: np.ndarray, noise_sd_m: float, s: SegmentSettings
) -> tuple[float, float] | None:
    """Total least squares line: its direction in [0, pi) and that direction's standard
    deviation, from the spread of the points along it and the larger of the residual and
    the sensor noise; None when the piece is too short to be a wall."""
    if len(points) < s.min_points:
        return None
    centred = points - points.mean(axis=0)
    # The 2 x 2 scatter's principal axis and smallest eigenvalue, in closed form.
    sxx, syy = float(centred[:, 0] @ centred[:, 0]), float(centred[:, 1] @ centred[:, 1])
    sxy = float(centred[:, 0] @ centred[:, 1])
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    along = centred @ np.array([math.cos(angle), math.sin(angle)])
    if float(along.max() - along.min()) < s.min_length_m:
        return None
    across = 0.5 * (sxx + syy) - math.hypot(0.5 * (sxx - syy), sxy)
    residual_sd = math.sqrt(max(across, 0.0) / max(len(points) - 2, 1))
    sd_m = max(residual_sd, noise_sd_m)
    angle_sd = max(sd_m / math.sqrt(float(along @ along)), s.min_angle_sd_rad)
    return angle % math.pi, angle_sd


class WallDirections:
    """Each particle's dominant wall direction, and the weight of a scan's walls against it.

    ``outlier_share`` is the density, relative to a perfect fit's, of a wall that follows
    no right angle; ``gain`` tempers the product over a scan's walls as the likelihood
    field's gain does over its beams."""

    SQUARE_SHARE_OFF = 0.25
    """Share of walls that fit the right angles below which the prior is switched off (the
    bundled mazes: 0.75; a room with slanted inner walls: 0.39; an octagon: 0.14-0.20)."""
    SQUARE_SHARE_FULL = 0.45
    """... and above which it weighs in full; in between it is scaled linearly."""
    PRIOR_WALLS = 5.0
    PRIOR_SHARE = 0.75
    """Benefit of the doubt: a new map counts as having seen PRIOR_WALLS walls, this share of
    them square, so that the first few odd walls do not switch the prior off."""

    OUTLIER_SHARE = 0.1
    """Default ``outlier_share``: an odd wall costs at most -log 0.1 = 2.3 in log weight."""
    GAIN = 1.0
    """Default ``gain``: the walls weigh in untempered."""

    def __init__(
        self, particles: int, outlier_share: float = OUTLIER_SHARE, gain: float = GAIN
    ) -> None:
        self._sum = np.zeros(particles, dtype=np.complex128)
        # How many walls each map has weighed, and how many of them fitted the right angles.
        self._seen = np.zeros(particles)
        self._square = np.zeros(particles)
        self.outlier_share = outlier_share
        self.gain = gain
        # The last _fit's (walls, headings, fit): the filter weighs a scan's walls and then
        # adds them at the same headings, with the directions unchanged in between.
        self._last_fit: tuple[WallSegments, np.ndarray, np.ndarray] | None = None

    def log_likelihood(self, headings_rad: np.ndarray, walls: WallSegments) -> np.ndarray:
        """Log weight factor ``(N,)`` of the scan's walls for particles at ``headings_rad``;
        zero for a particle whose map has no direction yet."""
        if not len(walls):
            return np.zeros(len(self._sum))
        fit = self._fit(headings_rad, walls)
        mixed = np.log(self.outlier_share + (1.0 - self.outlier_share) * fit).sum(axis=1)
        known = np.abs(self._sum) > 0.0
        return self.gain * self.confidence() * np.where(known, mixed, 0.0)

    def confidence(self) -> float:
        """How far the maps' walls bear out the right angles, from 0 (not at all: the prior is
        off) to 1: the share of their walls that fitted, with PRIOR_WALLS in favour. One value
        for all particles, so that their weights stay comparable (a particle whose prior
        counted less would otherwise be favoured for it)."""
        share = (float(self._square.mean()) + self.PRIOR_WALLS * self.PRIOR_SHARE) / (
            float(self._seen.mean()) + self.PRIOR_WALLS
        )
        ramp = (share - self.SQUARE_SHARE_OFF) / (self.SQUARE_SHARE_FULL - self.SQUARE_SHARE_OFF)
        return min(1.0, max(0.0, ramp))

    def add(self, headings_rad: np.ndarray, walls: WallSegments) -> None:
        """Put the scan's walls into each particle's map direction, weighted by their
        precision and by the chance that they do follow the right angles."""
        if not len(walls):
            return
        quadrupled = 4.0 * (headings_rad[:, None] + walls.angle_rad[None, :])
        precision = 1.0 / walls.angle_sd_rad**2
        known = np.abs(self._sum) > 0.0
        fit = self._fit(headings_rad, walls)
        chance = fit / (fit + self.outlier_share)
        if not known.all():  # a map's first walls: the consensus of the scan's walls
            chance = np.where(known[:, None], chance, self._consensus(walls)[None, :])
        self._last_fit = None  # the directions change
        self._sum += (chance * precision * np.exp(1j * quadrupled)).sum(axis=1)
        # The first walls set the direction: only later ones say whether the map is square.
        self._seen += np.where(known, len(walls), 0)
        self._square += np.where(known, chance.sum(axis=1), 0.0)

    def reorder(self, parents: np.ndarray) -> None:
        self._last_fit = None
        self._sum = self._sum[parents]
        self._seen = self._seen[parents]
        self._square = self._square[parents]

    def dominant_rad(self) -> np.ndarray:
        """Each particle's walls' angle off its map axes, in (-pi/4, pi/4] (NaN before it has
        seen a wall)."""
        return np.where(np.abs(self._sum) > 0.0, np.angle(self._sum) / 4.0, np.nan)

    def _fit(self, headings_rad: np.ndarray, walls: WallSegments) -> np.ndarray:
        """How well each wall fits each particle's direction, ``(N, S)`` in (0, 1]: a von Mises
        density in four times the mismatch, 1 for a perfect fit (``exp(-d^2 / 2 sd^2)`` for a
        small mismatch ``d``)."""
        last = self._last_fit
        if last is not None and last[0] is walls and np.array_equal(last[1], headings_rad):
            return last[2]
        quadrupled = 4.0 * (headings_rad[:, None] + walls.angle_rad[None, :])
        mismatch = np.angle(np.exp(1j * (quadrupled - np.angle(self._sum)[:, None])))
        fit = np.exp((np.cos(mismatch) - 1.0) / (16.0 * walls.angle_sd_rad**2))
        self._last_fit = (walls, np.array(headings_rad, copy=True), fit)
        return fit

    def _consensus(self, walls: WallSegments) -> np.ndarray:
        """For a map's first walls: the chance ``(S,)`` that each follows the direction most
        of them agree on (each wall tried as that direction, the best-supported one kept), so
        that one odd wall in the first scan does not set the direction askew."""
        quadrupled = 4.0 * walls.angle_rad
        variance = walls.angle_sd_rad[:, None] ** 2 + walls.angle_sd_rad[None, :] ** 2
        fit = np.exp((np.cos(quadrupled[:, None] - quadrupled[None, :]) - 1.0) / (16.0 * variance))
        best = int(np.argmax((fit / walls.angle_sd_rad[None, :] ** 2).sum(axis=1)))
        return fit[best] / (fit[best] + self.outlier_share)
