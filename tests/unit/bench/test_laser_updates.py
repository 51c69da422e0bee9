"""The map figures the laser-threshold benchmark chooses by: wall thickness and agreement
with a reference map, on grids whose answer is known; and one small run of its table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.bench import laser_updates
from backend.bench.laser_updates import LaserLog, agreement, measure_log, table, wall_thickness
from backend.slam.geometry import SensorGeometry
from backend.slam.grid_map import OccupancyGrid
from backend.slam.observation import Observation
from backend.slam.pose import Pose

RESOLUTION_M = 0.05


def grid_with(walls: np.ndarray) -> OccupancyGrid:
    """A grid (rows-down) whose ``walls`` cells are occupied and the rest free."""
    log_odds = np.where(walls, 3.0, -3.0).astype(np.float32)
    return OccupancyGrid(log_odds, (0.0, 0.0), RESOLUTION_M, 1.2, -0.35)


def room(shape: tuple[int, int] = (40, 60), doubled: bool = False) -> np.ndarray:
    walls = np.zeros(shape, dtype=bool)
    walls[5, 5:55] = walls[35, 5:55] = True
    walls[5:36, 5] = walls[5:36, 54] = True
    if doubled:
        walls[6, 5:55] = walls[34, 5:55] = True
        walls[5:36, 6] = walls[5:36, 53] = True
    return walls


def path(rows: int = 5) -> np.ndarray:
    return np.array([[k, 1.0 + 0.2 * k, 1.0, 0.0] for k in range(rows)], dtype=np.float64)


def test_single_walls_are_thinner_than_doubled_ones() -> None:
    single = wall_thickness(grid_with(room()))
    doubled = wall_thickness(grid_with(room(doubled=True)))
    assert 0.9 < single < 1.1  # a straight wall one cell thick (corners add a little)
    assert doubled > 1.6 * single
    assert math.isnan(wall_thickness(grid_with(np.zeros((10, 10), dtype=bool))))


def test_a_map_agrees_with_itself_and_not_with_a_bent_one() -> None:
    walls = room()
    same = agreement(grid_with(walls), path(), grid_with(walls), path())
    assert same == (1.0, 1.0)
    bent = np.zeros_like(walls)  # the right half shifted by 10 cells (50 cm)
    bent[:, :30] = walls[:, :30]
    bent[:30, 30:] = walls[10:, 30:]
    precision, recall = agreement(grid_with(bent), path(), grid_with(walls), path())
    assert precision < 0.85 and recall < 0.85


def test_agreement_places_the_maps_by_their_paths() -> None:
    """The same walls drawn 1 m further along x, with a path 1 m further too: they agree."""
    walls = room((40, 90))
    shifted = np.roll(walls, 20, axis=1)
    moved = path()
    moved[:, 1] += 20 * RESOLUTION_M
    assert agreement(grid_with(shifted), moved, grid_with(walls), path()) == (1.0, 1.0)
    assert agreement(grid_with(shifted), path(), grid_with(walls), path())[0] < 0.5


def corridor_log(scans: int = 40) -> LaserLog:
    """A lidar driving 5 cm a scan down a 1 m wide corridor with a wall across its end."""
    sensor = SensorGeometry(
        "lidar", tuple(np.linspace(-math.pi / 2, math.pi / 2, 91)), 4.0, noise_sd_m=0.005
    )
    observations = []
    for k in range(scans):
        pose = Pose(0.05 * k, 0.0, 0.0)
        ranges = np.full(sensor.beam_count, np.nan)
        for i, angle in enumerate(sensor.beam_angles_rad):
            c, s = math.cos(angle), math.sin(angle)
            hits = [(3.5 - pose.x) / c] if c > 1e-9 else []
            hits += [0.5 / abs(s)] if abs(s) > 1e-9 else []
            r = min(hits)
            if r < sensor.max_range_m:
                ranges[i] = r
        observations.append(Observation(t=0.1 * k, odom=pose, ranges_m=ranges))
    return LaserLog("corridor", sensor, observations, None)


def test_one_small_run_fills_the_table(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(laser_updates, "REFERENCE_PARTICLES", 4)
    rows = measure_log(corridor_log(), [(3, 0.0, 0.0), (3, 0.5, 0.5)], seeds=(0, 1))
    every, thresholded = rows
    assert every.processed == every.scans == 40 and every.runs == 2
    assert thresholded.processed == 1 + 39 // 10  # the first, then every 0.5 m
    assert every.precision > 0.9 and thresholded.precision > 0.9  # straight walls, exact odometry
    lines = table(rows)
    assert len(lines) == 4 and lines[2].startswith("| corridor | 3 | every scan | 40 of 40 |")
