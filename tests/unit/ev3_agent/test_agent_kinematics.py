"""Wheel kinematics on the agent: how far and how fast each wheel turns for a move or a turn."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

AGENT_DIR = Path(__file__).resolve().parents[3] / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_config  # noqa: E402
import agent_kinematics  # noqa: E402

CONFIG = agent_config.load_config(None, {"token": "kinematics-token"})  # 56 mm wheels, 12 cm axle


def test_a_move_turns_both_wheels_alike_by_distance_over_circumference() -> None:
    left, right, degrees = agent_kinematics.wheel_plan({"type": "move", "distance_m": 0.1}, CONFIG)
    assert degrees == pytest.approx(0.1 / (math.pi * 0.056) * 360.0)  # 204.6 degrees
    assert left == right == pytest.approx(0.1 / (math.pi * 0.056) * 360.0)  # 0.1 m/s default
    left, right, degrees = agent_kinematics.wheel_plan(
        {"type": "move", "distance_m": -0.1, "speed_m_per_s": 0.05}, CONFIG
    )
    assert left == right == pytest.approx(-0.05 / (math.pi * 0.056) * 360.0)
    assert degrees > 0


def test_a_turn_runs_the_wheels_opposite_by_half_the_axle_track_of_arc() -> None:
    left, right, degrees = agent_kinematics.wheel_plan({"type": "rotate", "angle_deg": 90}, CONFIG)
    arc_m = math.pi / 2 * 0.12 / 2
    assert degrees == pytest.approx(arc_m / (math.pi * 0.056) * 360.0)
    assert right == pytest.approx(57.3 * 0.12 / 0.056) and left == -right  # counter-clockwise
    left, right, _ = agent_kinematics.wheel_plan({"type": "rotate", "angle_deg": -90}, CONFIG)
    assert left > 0 > right


def test_wheel_speeds_for_the_speed_limit() -> None:
    assert agent_kinematics.move_wheel_speed_deg_per_s(
        {"speed_m_per_s": 1.0}, CONFIG
    ) == pytest.approx(360.0 / (math.pi * 0.056))
    assert agent_kinematics.rotate_wheel_speed_deg_per_s(
        {"speed_deg_per_s": 100.0}, CONFIG
    ) == pytest.approx(100.0 * 0.12 / 0.056)
