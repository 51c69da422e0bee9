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


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_new_command_replaces_the_one_waiting_instead_of_queueing() -> None:
    policy = TeleopPolicy()
    for _ in range(8):  # eight quick presses of W book one step, not eight
        policy.push("w")
    assert policy.pending == 1
    policy.push("a")  # the latest wins
    assert policy.decide(OBSERVATION, None) == [Rotate(math.radians(15.0))]
    assert policy.pending == 0
    assert policy.decide(OBSERVATION, None) == []


def test_a_script_of_keys_still_plays_in_turn() -> None:
    policy = TeleopPolicy("ww", finish_when_idle=True)
    assert policy.pending == 2
    assert policy.decide(OBSERVATION, None) == [Move(STEP_M)]
    assert policy.decide(OBSERVATION, None) == [Move(STEP_M)]
    assert policy.decide(OBSERVATION, None) is None


def test_clear_drops_what_waits() -> None:
    policy = TeleopPolicy()
    policy.push("forward")
    policy.clear()
    assert policy.pending == 0 and policy.decide(OBSERVATION, None) == []


def test_the_report_says_what_waits_what_plays_and_for_how_long() -> None:
    clock = Clock()
    policy = TeleopPolicy(clock=clock)
    idle = {"pending": None, "playing": None, "busy_s": 0.0, "last_s": None}
    assert policy.report() == idle
    policy.push("w")
    assert policy.report() == {**idle, "pending": "forward"}
    policy.decide(OBSERVATION, None)  # the move of "forward" begins
    policy.push("d")
    clock.now += 1.25  # the move, then the scan after it
    assert policy.report() == {**idle, "pending": "right", "playing": "forward", "busy_s": 1.25}
    policy.decide(OBSERVATION, None)  # the scan after "forward" is in: "right" plays
    clock.now += 0.5
    assert policy.report() == {**idle, "playing": "right", "busy_s": 0.5, "last_s": 1.25}
    clock.now += 4.5
    policy.decide(OBSERVATION, None)  # nothing waits: the robot is idle
    assert policy.report() == {**idle, "last_s": 5.0}


def test_halt_ends_the_command_being_played() -> None:
    clock = Clock()
    policy = TeleopPolicy(clock=clock)
    policy.push("s")
    policy.decide(OBSERVATION, None)
    policy.halt()  # the run paused before the scan after the move
    clock.now += 30.0
    assert policy.report()["playing"] is None and policy.report()["busy_s"] == 0.0
    policy.decide(OBSERVATION, None)
    assert policy.report()["last_s"] is None  # the pause is not counted as the command's time
