"""The policy interface and the loop that runs a policy through a robot link.

One step is one scan: the link scans where the robot stands, the policy looks
at the observation and answers with the moves to make before the next scan.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from backend.explore.actions import Action
from backend.links.base import RobotLink
from backend.slam.observation import Observation


class Policy(Protocol):
    def decide(self, observation: Observation) -> list[Action] | None:
        """Return the moves to make before the next scan, or None when the policy is done."""
        ...


def run_policy(
    link: RobotLink,
    policy: Policy,
    max_steps: int,
    on_observation: Callable[[Observation], None] = lambda _: None,
) -> int:
    """Scan, report, act; repeat until the policy is done or ``max_steps`` scans. Returns the scans."""
    for step in range(max_steps):
        observation = link.scan()
        on_observation(observation)
        actions = policy.decide(observation)
        if actions is None:
            return step + 1
        for action in actions:
            action.apply(link)
    return max_steps
