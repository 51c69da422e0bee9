"""Correlative matching: a known offset is recovered, a corridor's covariance is long along it,
and a match at the window's border is flagged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.slam.correlative_matching import PointField, SearchWindow, correlative_match


def wall_points(corner: bool, spacing_m: float = 0.01) -> np.ndarray:
    """Points along a 1 m wall on y = 0 and, with ``corner``, a 0.6 m wall on x = 0."""
    xs = np.arange(0.0, 1.0, spacing_m)
    points = [np.column_stack([xs, np.zeros_like(xs)])]
    if corner:
        ys = np.arange(spacing_m, 0.6, spacing_m)
        points.append(np.column_stack([np.zeros_like(ys), ys]))
    return np.concatenate(points)


def moved(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """The points as seen from ``pose``: their coordinates in that pose's frame."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = points[:, 0] - x, points[:, 1] - y
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def test_a_known_offset_of_a_corner_is_recovered() -> None:
    walls = wall_points(corner=True)
    truth = (0.04, -0.03, math.radians(2.0))
    rng = np.random.default_rng(0)
    seen = moved(walls[::3], truth) + rng.normal(scale=0.003, size=(len(walls[::3]), 2))
    match = correlative_match(PointField(walls), seen, np.zeros(3), SearchWindow())
    assert match.pose[0] == pytest.approx(truth[0], abs=0.011)
    assert match.pose[1] == pytest.approx(truth[1], abs=0.011)
    assert match.pose[2] == pytest.approx(truth[2], abs=math.radians(0.6))
    assert match.overlap > 0.9 and not match.at_edge
    assert np.all(np.linalg.eigvalsh(match.covariance) > 0)


def test_along_a_straight_wall_the_match_is_uncertain_only_along_it() -> None:
    walls = wall_points(corner=False)
    seen = moved(walls[20:80:2], (0.0, 0.0, 0.0))
    match = correlative_match(PointField(walls), seen, np.zeros(3), SearchWindow(), gain=0.2)
    sd_x, sd_y = math.sqrt(match.covariance[0, 0]), math.sqrt(match.covariance[1, 1])
    assert sd_x > 2 * sd_y  # x runs along the wall: the points fit anywhere along it


def test_a_match_outside_the_window_is_flagged() -> None:
    walls = wall_points(corner=True)
    seen = moved(walls[::3], (0.2, 0.0, 0.0))  # 20 cm off, the window reaches 5 cm
    match = correlative_match(PointField(walls), seen, np.zeros(3), SearchWindow(xy_m=0.05))
    assert match.at_edge


def test_a_field_needs_points() -> None:
    with pytest.raises(ValueError, match="at least one point"):
        PointField(np.zeros((0, 2)))
