"""What a client is told when an EV3 session cannot connect: one sentence per cause, naming
the cause and what to do, never a prefix said twice (backend/service/robot_targets.py)."""

from __future__ import annotations

import socket

import pytest

from backend.links.agent_channel import (
    AgentBusyError,
    AgentRefusedError,
    AgentUnreachableError,
    AuthenticationError,
    IncompatibleAgentError,
)
from backend.links.base import LinkError
from backend.service.errors import ServiceError
from backend.service.robot_targets import RobotTarget, RobotTargets, WrongTokenBrake

TARGET = RobotTarget("192.168.0.42", 8765, ((socket.AF_INET, ("192.168.0.42", 8765)),))


def targets() -> RobotTargets:
    return RobotTargets(("192.168.0.0/16",), brake=WrongTokenBrake(sleep=lambda _: None))


def answer(error: LinkError, holder: str | None = None) -> str:
    """The detail of the 502 the client gets for ``error`` raised while connecting."""
    with pytest.raises(ServiceError) as refused, targets().connecting(TARGET, lambda: holder):
        raise error
    assert refused.value.status == 502
    return refused.value.detail


def busy() -> AgentBusyError:
    return AgentBusyError(
        "the EV3 agent refused the connection: busy: another controller is connected",
        "busy",
        "another controller is connected",
    )


def test_busy_names_the_session_of_this_server_that_holds_the_agent() -> None:
    assert answer(busy(), holder="5f3a") == (
        "the EV3 agent at 192.168.0.42:8765 is busy: session 5f3a of this server is connected "
        "to it; stop or delete that session, then connect again"
    )


def test_busy_with_a_controller_elsewhere_says_so_and_not_that_no_agent_answered() -> None:
    assert answer(busy()) == (
        "the EV3 agent at 192.168.0.42:8765 is busy with another controller (another server, "
        "or a program on the brick); stop that one, then connect again"
    )


def test_a_wrong_token_says_which_token_to_give_and_how_slow_the_answers_get() -> None:
    wrong = AuthenticationError(
        "the EV3 agent refused the connection: bad_token: wrong token", "bad_token", "wrong token"
    )
    assert answer(wrong) == (
        "the EV3 agent at 192.168.0.42:8765 refused the token; enter the one the agent was "
        "started with (its --token or EV3_AGENT_TOKEN), and mind that wrong tokens for "
        "192.168.0.42 are answered ever more slowly (this one after 0.5 s)"
    )


@pytest.mark.parametrize(
    ("error", "text"),
    [
        (
            AuthenticationError("x", "version_mismatch", "this agent speaks protocol version 2"),
            "the EV3 agent at 192.168.0.42:8765 speaks another protocol version (this agent "
            "speaks protocol version 2); run the ev3_agent that comes with this server",
        ),
        (
            AgentRefusedError("x", "throttled", "too many wrong tokens: try again in 4 s"),
            "the EV3 agent at 192.168.0.42:8765 is slowing down wrong tokens and turned this "
            "attempt away; wait a few seconds, then connect again with the right token",
        ),
        (
            AgentRefusedError("x", "timeout", "no hello in time"),
            "the EV3 agent at 192.168.0.42:8765 did not get the hello in time; check the "
            "network to the brick, then connect again",
        ),
        (
            IncompatibleAgentError("welcome lacks robot (its calibration)"),
            "the EV3 agent at 192.168.0.42:8765 cannot be used: its welcome lacks robot (its "
            "calibration); it is an ev3_agent of another version: run the one that comes with "
            "this server",
        ),
        (
            AgentUnreachableError("cannot reach an EV3 agent at 192.168.0.42:8765: refused"),
            "cannot reach an EV3 agent at 192.168.0.42:8765 (is ev3_agent.py running there, "
            "and are the address and port right?)",
        ),
    ],
)
def test_every_other_cause_is_one_sentence_of_its_own(error: LinkError, text: str) -> None:
    assert answer(error) == text


def test_no_answer_says_a_prefix_twice() -> None:
    wrong = AuthenticationError("x", "bad_token", "wrong token")
    for error in (busy(), wrong, IncompatibleAgentError("welcome has last_seq = -1, not a count")):
        detail = answer(error)
        assert detail.count("EV3 agent") == 1, detail
        assert "wrong token (wrong token)" not in detail
        assert "ev3_agent.py running" not in detail  # that is for when no agent answered
