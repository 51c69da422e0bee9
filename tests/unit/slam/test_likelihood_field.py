"""The likelihood field scores end points by their distance to the nearest obstacle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.slam.geometry import SensorGeometry
from backend.slam.likelihood_field import LikelihoodField
from backend.slam.tile_map import TiledMaps

SENSOR = SensorGeometry("ir", tuple(math.radians(a) for a in range(0, 360, 30)), max_range_m=1.0)


def square_room_map(half_m: float = 0.505, res: float = 0.01) -> TiledMaps:
    """A map whose hits are the walls of a square around the origin (walls on cell centres)."""
    maps = TiledMaps(1, res, 16)
    edge = np.arange(-half_m, half_m, res / 2)
    xs = np.concatenate([edge, edge, np.full_like(edge, -half_m), np.full_like(edge, half_m)])
    ys = np.concatenate([np.full_like(edge, -half_m), np.full_like(edge, half_m), edge, edge])
    ix, iy = maps.cell_of(xs, ys)
    cells = np.unique(np.stack([ix, iy]), axis=1)
    maps.add(np.zeros(cells.shape[1], dtype=np.int64), cells[0], cells[1], 2.0)
    return maps


def square_ranges(pose: tuple[float, float, float], half_m: float = 0.505) -> np.ndarray:
    out = []
    for a in SENSOR.beam_angles_rad:
        c, s = math.cos(pose[2] + a), math.sin(pose[2] + a)
        candidates = []
        if abs(c) > 1e-9:
            candidates += [(half_m - pose[0]) / c, (-half_m - pose[0]) / c]
        if abs(s) > 1e-9:
            candidates += [(half_m - pose[1]) / s, (-half_m - pose[1]) / s]
        out.append(
            min(
                d
                for d in candidates
                if d > 0
                and abs(pose[0] + d * c) <= half_m + 1e-9
                and abs(pose[1] + d * s) <= half_m + 1e-9
            )
        )
    return np.array(out)


def test_true_pose_scores_best_and_offsets_score_worse() -> None:
    maps = square_room_map()
    field = LikelihoodField(sigma_m=0.015, window_cells=3, occupied_log_odds=1.0)
    ranges = square_ranges((0.1, -0.05, 0.2))
    offsets = np.linspace(-0.08, 0.08, 9)  # 2 cm steps: cell centres quantise by 0.5 cm
    for axis in range(3):
        poses = np.tile([0.1, -0.05, 0.2], (9, 1))
        poses[:, axis] += offsets if axis < 2 else offsets / 2
        ll = field.log_likelihood(maps, np.zeros(9, dtype=np.int64), poses, ranges, SENSOR)
        assert int(np.argmax(ll)) == 4
        assert ll[0] <= ll[2] < ll[3] < ll[4] and ll[8] <= ll[6] < ll[5] < ll[4]


def test_no_return_beams_carry_no_evidence() -> None:
    maps = square_room_map()
    field = LikelihoodField(sigma_m=0.015, window_cells=3, occupied_log_odds=1.0)
    ranges = square_ranges((0.0, 0.0, 0.0))
    poses = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]])
    partial = ranges.copy()
    partial[::2] = np.nan
    full_ll = field.log_likelihood(maps, np.zeros(2, dtype=np.int64), poses, ranges, SENSOR)
    part_ll = field.log_likelihood(maps, np.zeros(2, dtype=np.int64), poses, partial, SENSOR)
    assert part_ll[0] > part_ll[1]  # the remaining beams still discriminate
    assert part_ll[0] < full_ll[0]  # fewer (good) beams, less evidence
    odd_only = SensorGeometry("ir", SENSOR.beam_angles_rad[1::2], max_range_m=1.0)
    reduced = field.log_likelihood(maps, np.zeros(2, dtype=np.int64), poses, ranges[1::2], odd_only)
    np.testing.assert_allclose(part_ll, reduced)  # a NaN beam is as if it were not there
    nothing = np.full_like(ranges, np.nan)
    assert field.log_likelihood(
        maps, np.zeros(2, dtype=np.int64), poses, nothing, SENSOR
    ).tolist() == [0.0, 0.0]


def test_each_particle_is_scored_in_its_own_map() -> None:
    maps = TiledMaps(2, 0.01, 16)
    room = square_room_map()
    # Map 1 is empty; map 0 has the room.
    ix, iy = np.mgrid[-60:60, -60:60]
    level = room.lookup(np.array(0), ix, iy)
    sel = level > 0
    maps.add(np.zeros(int(sel.sum()), dtype=np.int64), ix[sel], iy[sel], 2.0)
    field = LikelihoodField(sigma_m=0.015, window_cells=2, occupied_log_odds=1.0)
    ll = field.log_likelihood(
        maps, np.array([0, 1]), np.zeros((2, 3)), square_ranges((0, 0, 0)), SENSOR
    )
    assert ll[0] > ll[1]
    assert ll[1] == field.gain * len(SENSOR.beam_angles_rad) * math.log(field.z_rand)


def test_no_return_evidence_penalises_a_wall_across_a_silent_beam() -> None:
    maps = TiledMaps(2, 0.01, 16)
    # Map 1 has a wall 0.3 m ahead (x = 0.30 ... 0.31), map 0 is empty.
    ys = np.arange(-20, 21)
    maps.add(np.ones(ys.size, dtype=np.int64), np.full(ys.size, 30), ys, 2.0)
    field = LikelihoodField(sigma_m=0.015, occupied_log_odds=1.0, no_return_step_m=0.015)
    ranges = np.full(len(SENSOR.beam_angles_rad), np.nan)  # nothing seen anywhere
    ll = field.no_return_log_likelihood(maps, np.array([0, 1]), np.zeros((2, 3)), ranges, SENSOR)
    assert ll[0] == 0.0
    assert ll[1] == pytest.approx(field.gain * math.log(field.z_rand))  # only the beam at 0 deg
    # Off by default; on, it adds to the end-point score.
    assert LikelihoodField(sigma_m=0.015, occupied_log_odds=1.0).log_likelihood(
        maps, np.array([1]), np.zeros((1, 3)), ranges, SENSOR
    ).tolist() == [0.0]
    assert field.log_likelihood(maps, np.array([1]), np.zeros((1, 3)), ranges, SENSOR)[0] < 0
    # A wall beyond the sensor's range (1.0 m here) is no contradiction.
    far = TiledMaps(1, 0.01, 16)
    far.add(np.zeros(ys.size, dtype=np.int64), np.full(ys.size, 120), ys, 2.0)
    assert (
        field.no_return_log_likelihood(far, np.array([0]), np.zeros((1, 3)), ranges, SENSOR)[0]
        == 0.0
    )
