"""Policies by name, as the command line and the dashboard choose them."""

from __future__ import annotations

from collections.abc import Iterable

from backend.explore.frontier_explorer import ExplorerSettings, FrontierExplorer, FrontierPolicy
from backend.explore.policy import Policy
from backend.explore.teleop import TeleopPolicy
from backend.explore.wall_follow import WallFollowPolicy
from backend.slam.geometry import RobotGeometry, SensorGeometry

POLICY_NAMES = ("explore", "wall-follow", "teleop")


def make_policy(
    name: str,
    sensor: SensorGeometry,
    robot: RobotGeometry,
    *,
    teleop_commands: Iterable[str] = (),
    finish_when_idle: bool = False,
) -> Policy:
    """Build a policy; ValueError names the choices for an unknown name."""
    if name == "explore":
        return FrontierPolicy(FrontierExplorer(ExplorerSettings(robot_radius_m=robot.radius_m)))
    if name == "wall-follow":
        return WallFollowPolicy(sensor, robot_radius_m=robot.radius_m)
    if name == "teleop":
        return TeleopPolicy(teleop_commands, finish_when_idle=finish_when_idle)
    raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)}")
