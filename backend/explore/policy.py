"""The policy interface and the loop that runs a policy through a robot link.

One step is one scan: the link scans where the robot stands, the policy looks
at the observation (and, where SLAM runs beside it, the estimate it led to) and
answers with the moves to make before the next scan.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from backend.explore.actions import Action
from backend.explore.slam_view import SlamView
from backend.links.base import RobotLink
from backend.slam.engine import SlamEngine
from backend.slam.observation import Observation


class Policy(Protocol):
    @property
    def needs_map(self) -> bool:
        """Whether the policy plans on the SLAM estimate, so that SLAM must run beside it."""
        ...

    def decide(self, observation: Observation, slam: SlamView | None) -> list[Action] | None:
        """Return the moves to make before the next scan, or None when the policy is done.

        ``slam`` is the estimate after ``observation`` was taken in; None where no SLAM
        runs, which only a policy that does not need the map is given.
        """
        ...


def run_policy(
    link: RobotLink,
    policy: Policy,
    max_steps: int,
    on_observation: Callable[[Observation], None] = lambda _: None,
    engine: SlamEngine | None = None,
) -> int:
    """Scan, report, update ``engine`` (if given), act; repeat until the policy is done or
    ``max_steps`` scans. Returns the scans. A policy that needs the map needs an engine."""
    if policy.needs_map and engine is None:
        raise ValueError("this policy plans on the SLAM map: run it with a SLAM engine")
    for step in range(max_steps):
        observation = link.scan()
        on_observation(observation)
        slam = SlamView.of(engine, engine.update(observation)) if engine is not None else None
        actions = policy.decide(observation, slam)
        if actions is None:
            return step + 1
        for action in actions:
            action.apply(link)
    return max_steps
