"""What a policy asks the robot to do after a scan: straight moves and turns on the spot."""

from __future__ import annotations

from dataclasses import dataclass

from backend.links.base import RobotLink


@dataclass(frozen=True)
class Move:
    """Drive straight; negative distances drive backwards."""

    distance_m: float

    def apply(self, link: RobotLink) -> None:
        link.move(self.distance_m)


@dataclass(frozen=True)
class Rotate:
    """Turn on the spot, counter-clockwise positive."""

    angle_rad: float

    def apply(self, link: RobotLink) -> None:
        link.rotate(self.angle_rad)


Action = Move | Rotate
