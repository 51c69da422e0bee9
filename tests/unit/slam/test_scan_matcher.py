"""Scan matching climbs from a wrong pose to where the scan fits the particle's own map."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from backend.slam.likelihood_field import LikelihoodField
from backend.slam.scan_matcher import ScanMatcher

_spec = importlib.util.spec_from_file_location(
    "likelihood_helpers", Path(__file__).with_name("test_likelihood_field.py")
)
assert _spec is not None and _spec.loader is not None
helpers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(helpers)


def test_refine_recovers_an_offset_pose() -> None:
    maps = helpers.square_room_map()
    truth = (0.1, -0.05, 0.2)
    ranges = helpers.square_ranges(truth)
    field = LikelihoodField(sigma_m=0.02, window_cells=3, occupied_log_odds=1.0)
    matcher = ScanMatcher(field, iterations=14, step_xy_m=0.02, step_theta_rad=0.02)
    start = np.array([[0.12, -0.07, 0.17], [0.085, -0.03, 0.23], [0.1, -0.05, 0.2]])
    refined, score = matcher.refine(
        maps, np.zeros(3, dtype=np.int64), start, ranges, helpers.SENSOR
    )
    before = field.log_likelihood(maps, np.zeros(3, dtype=np.int64), start, ranges, helpers.SENSOR)
    assert (score >= before).all()
    np.testing.assert_allclose(refined[:, :2], np.tile(truth[:2], (3, 1)), atol=0.008)
    np.testing.assert_allclose(refined[:, 2], truth[2], atol=math.radians(1.5))


def test_each_particle_climbs_in_its_own_map() -> None:
    room = helpers.square_room_map()
    ix, iy = np.mgrid[-60:60, -60:60]
    occupied = room.lookup(np.array(0), ix, iy) > 0
    from backend.slam.tile_map import TiledMaps

    maps = TiledMaps(2, 0.01, 16)
    # Map 1 holds the same room shifted by 3 cm along x.
    maps.add(np.zeros(int(occupied.sum()), dtype=np.int64), ix[occupied], iy[occupied], 2.0)
    maps.add(np.ones(int(occupied.sum()), dtype=np.int64), ix[occupied] + 3, iy[occupied], 2.0)
    ranges = helpers.square_ranges((0.0, 0.0, 0.0))
    field = LikelihoodField(sigma_m=0.02, window_cells=3, occupied_log_odds=1.0)
    refined, _ = ScanMatcher(field, iterations=12, step_xy_m=0.02).refine(
        maps, np.array([0, 1]), np.zeros((2, 3)), ranges, helpers.SENSOR
    )
    assert abs(refined[0, 0]) < 0.008 and abs(refined[1, 0] - 0.03) < 0.008
