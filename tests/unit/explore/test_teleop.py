import math

import numpy as np
import pytest

from backend.explore.actions import Move, Rotate
from backend.explore.teleop import STEP_M, TeleopPolicy, command_for_key
from backend.slam.observation import Observation
from backend.slam.pose import Pose

OBSERVATION = Observation(t=0.0, odom=Pose(0.0, 0.0, 0.0), ranges_m=np.full(36, np.nan))


@pytest.mark.parametrize(
    ("key", "command"),
    [
        ("w", "forward"),
        ("S", "back"),
        ("a", "left"),
        ("d", "right"),
        ("ArrowUp", "forward"),
        ("left", "left"),
    ],
)
def test_keys_map_to_commands(key: str, command: str) -> None:
    assert command_for_key(key) == command


def test_unknown_key_says_what_is_allowed() -> None:
    with pytest.raises(ValueError, match="W/A/S/D"):
        command_for_key("q")


def test_plays_one_command_per_scan_then_finishes() -> None:
    policy = TeleopPolicy("wad", finish_when_idle=True)
    first = policy.decide(OBSERVATION, None)
    second = policy.decide(OBSERVATION, None)
    third = policy.decide(OBSERVATION, None)
    assert first == [Move(STEP_M)]
    assert second is not None and isinstance(second[0], Rotate) and second[0].angle_rad > 0
    assert third is not None and isinstance(third[0], Rotate) and third[0].angle_rad < 0
    assert math.isclose(second[0].angle_rad, -third[0].angle_rad)
    assert policy.decide(OBSERVATION, None) is None


def test_live_teleop_waits_for_commands() -> None:
    policy = TeleopPolicy()
    assert policy.decide(OBSERVATION, None) == []
    policy.push("s")
    assert policy.pending == 1
    assert policy.decide(OBSERVATION, None) == [Move(-STEP_M)]
