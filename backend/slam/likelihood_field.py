"""The likelihood-field (endpoint) measurement model (Probabilistic Robotics, ch. 6.4).

A beam is scored by how close its end point falls to an obstacle in the
particle's map, not by casting it through the map:

    p(z | x, m) = z_hit · exp(-d² / 2 sigma²) + z_rand,

with d the distance from the end point to the nearest occupied cell. The
nearest obstacle is searched in a small window of cells around the end point
(a truncated likelihood field, as GMapping does), so no distance transform of
every particle's map is needed: for particles x beams x window cells it is one
compiled loop over the copy-on-write tiles (``kernels.likelihood``), and the formula
above is numpy over particles x beams.

Beams without a return (NaN, or at/over the maximum range) carry no end point
and are skipped, as in Thrun's model where max-range readings are excluded
from the field; so are readings below the minimum range. A scan of a laser
with hundreds of beams would make the weights absurdly peaked (beams are not
independent), so at most ``max_beams`` evenly spread beams are used and the
sum of log-likelihoods is scaled by ``gain`` (< 1 tempers it).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from backend.slam.cone_model import ARC_POINTS, arc_rays
from backend.slam.geometry import SensorGeometry, returned_beams, sensor_origins
from backend.slam.kernels.likelihood import beam_nearest_d2
from backend.slam.tile_map import TiledMaps


@dataclass(frozen=True)
class LikelihoodField:
    """Parameters of the truncated likelihood field; the defaults are the EV3's.

    ``SlamSettings`` says why; ``sigma_m`` and ``occupied_log_odds`` have no default, as they
    follow from the sensor and the inverse sensor model (``SlamSettings.likelihood_field``)."""

    sigma_m: float  # spread of the end point around the wall: sensor noise and cell size
    occupied_log_odds: float  # a cell at or above this counts as an obstacle
    window_cells: int = 2  # the nearest obstacle is searched within ± this many cells
    z_rand: float = 0.05  # floor for outliers and unmapped space, relative to z_hit = 1
    max_beams: int = 60  # at most this many evenly spread beams are scored
    gain: float = 0.2  # scales the sum of the beams' log-likelihoods: < 1 tempers it
    no_return_step_m: float | None = None  # see no_return_log_likelihood; None: off
    no_return_margin_m: float = 0.05  # obstacles this close to the maximum range are excused

    def log_likelihood(
        self,
        maps: TiledMaps,
        map_ids: np.ndarray,
        poses: np.ndarray,
        ranges_m: np.ndarray,
        sensor: SensorGeometry,
        beams: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """log p(scan | pose_i, map_i) up to a constant, for every particle: shape (N,).

        ``beams``: :meth:`scored_beams` of this scan, when the caller scores it many times
        (the scan matcher)."""
        total = np.zeros(poses.shape[0])
        if self.no_return_step_m is not None:
            total += self.no_return_log_likelihood(maps, map_ids, poses, ranges_m, sensor)
        ranges, angles = beams if beams is not None else self.scored_beams(ranges_m, sensor)
        if ranges.size == 0:
            return total
        res = maps.resolution_m
        # (N, B): squared distance, in cells, from every end point to the nearest obstacle
        # within the window of its particle's map (a compiled loop over the window's cells).
        ox, oy = sensor.offset_m
        d2 = beam_nearest_d2(
            *maps.tables(),
            _as_int64(map_ids),
            np.ascontiguousarray(poses, dtype=np.float64),
            float(ox),
            float(oy),
            ranges,
            angles,
            res,
            int(self.window_cells),
            float(self.occupied_log_odds),
        )
        if sensor.is_cone:  # the wall may be anywhere on the arc: its best point counts
            d2 = d2.reshape(poses.shape[0], -1, ARC_POINTS).min(axis=-1)
        # log(exp(-d² / 2 sigma²) + z_rand) per beam, d in metres (in place: one buffer).
        per_beam = np.multiply(d2, res * res, dtype=np.float64)
        np.negative(per_beam, out=per_beam)
        np.divide(per_beam, 2.0 * self.sigma_m**2, out=per_beam)
        np.exp(per_beam, out=per_beam)
        np.add(per_beam, self.z_rand, out=per_beam)
        np.log(per_beam, out=per_beam)
        return total + self.gain * per_beam.sum(axis=-1)

    def scored_beams(
        self, ranges_m: np.ndarray, sensor: SensorGeometry
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ranges and angles ``(B,)`` of the beams scored: those with a return, at most
        ``max_beams`` of them evenly spread; for a cone sensor each beam's arc, ARC_POINTS
        rays in a row (``cone_model.arc_rays``)."""
        ranges_m = np.asarray(ranges_m, dtype=np.float64)
        beams = np.flatnonzero(returned_beams(ranges_m, sensor))
        if beams.size > self.max_beams:
            beams = beams[_spread(beams.size, self.max_beams)]
        if sensor.is_cone:
            arc_angles, arc_ranges = arc_rays(sensor, ranges_m, beams)
            return np.ascontiguousarray(arc_ranges.ravel()), np.ascontiguousarray(
                arc_angles.ravel()
            )
        angles = np.asarray(sensor.beam_angles_rad, dtype=np.float64)[beams]
        return ranges_m[beams], angles

    def no_return_log_likelihood(
        self,
        maps: TiledMaps,
        map_ids: np.ndarray,
        poses: np.ndarray,
        ranges_m: np.ndarray,
        sensor: SensorGeometry,
    ) -> np.ndarray:
        """Negative information: a beam that saw nothing is unlikely where the map has a wall.

        The likelihood field alone ignores no-return beams, so a particle whose map
        puts a wall across such a beam is not penalised; with a 0.7 m IR sensor a
        third of the beams return nothing, which is much unused evidence. Each
        no-return beam is sampled every ``no_return_step_m`` up to the maximum range
        (less a margin); if any sample lies in an obstacle of the particle's map,
        the beam scores ``log z_rand`` (an unexplained reading), otherwise 0.
        """
        ranges = np.asarray(ranges_m, dtype=np.float64)
        silent = np.flatnonzero(np.isnan(ranges) | (np.nan_to_num(ranges) >= sensor.max_range_m))
        step = self.no_return_step_m
        reach = sensor.max_range_m - self.no_return_margin_m
        if silent.size == 0 or step is None or reach <= 0:
            return np.zeros(poses.shape[0])
        res = maps.resolution_m
        distances = np.arange(max(sensor.min_range_m, step), reach, step) / res  # in cells
        angles = poses[:, 2:3] + np.asarray(sensor.beam_angles_rad)[silent][None, :]
        sx, sy = sensor_origins(poses, sensor)
        # (N, S, D) sample points, in cells: every distance along every silent beam of every
        # particle.
        ix = np.floor((sx / res)[:, None, None] + np.cos(angles)[..., None] * distances)
        iy = np.floor((sy / res)[:, None, None] + np.sin(angles)[..., None] * distances)
        level = maps.lookup(
            np.asarray(map_ids)[:, None, None], ix.astype(np.int64), iy.astype(np.int64)
        )
        blocked = (level >= self.occupied_log_odds).any(axis=-1)
        return self.gain * np.log(self.z_rand) * blocked.sum(axis=-1)


@functools.lru_cache(maxsize=64)
def _spread(count: int, keep: int) -> np.ndarray:
    """``keep`` evenly spread indices of ``count`` (read-only: the cache hands it out)."""
    chosen = np.linspace(0, count - 1, keep).round().astype(np.int64)
    chosen.flags.writeable = False
    return chosen


def _as_int64(map_ids: np.ndarray) -> np.ndarray:
    """One map id per particle, as the kernels take them."""
    return np.ascontiguousarray(map_ids, dtype=np.int64).reshape(-1)
