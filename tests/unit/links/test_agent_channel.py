"""The channel's first connection: which refusals are final, which are tried again, and what
the error says when the connect timeout runs out (no sockets: the attempts are scripted)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from backend.links.agent_channel import (
    AgentBusyError,
    AgentChannel,
    AgentRefusedError,
    AgentUnreachableError,
    AuthenticationError,
    ChannelTiming,
    IncompatibleAgentError,
)
from backend.links.base import LinkError

TIMING = ChannelTiming(connect_timeout_s=0.3, backoff_initial_s=0.01, backoff_max_s=0.02)


class ScriptedChannel(AgentChannel[None]):
    """A channel whose connection attempts fail as scripted, the last one over and over."""

    def __init__(self, failures: list[LinkError]) -> None:
        super().__init__(
            "127.0.0.1", 8765, "token", on_welcome=lambda *_: None, on_message=lambda _: None
        )
        self.timing = TIMING
        self._failures: Iterator[LinkError] = iter(failures)
        self._last = failures[-1]
        self.attempts = 0

    def _connect_once(self, timeout_s: float) -> None:
        self.attempts += 1
        raise next(self._failures, self._last)


def busy() -> AgentBusyError:
    return AgentBusyError(
        "the EV3 agent refused the connection: busy: another controller is connected",
        "busy",
        "another controller is connected",
    )


@pytest.mark.parametrize(
    "final",
    [
        busy(),
        AuthenticationError("refused: bad_token", "bad_token", "wrong token"),
        IncompatibleAgentError("welcome lacks robot (its calibration)"),
    ],
)
def test_a_final_refusal_is_raised_at_once_without_retrying(final: LinkError) -> None:
    channel = ScriptedChannel([final])
    started = time.monotonic()
    with pytest.raises(type(final)):
        channel._connect_with_retries(TIMING.connect_timeout_s)
    assert channel.attempts == 1
    assert time.monotonic() - started < TIMING.connect_timeout_s / 2
    assert channel.last_error == str(final)


def test_a_refusal_is_not_hidden_by_a_later_attempt_the_timeout_cut_short() -> None:
    # The agent turned us away (throttled), and the last attempt, begun with little time
    # left, timed out in its handshake: the answer is the agent's, not "cannot reach".
    throttled = AgentRefusedError("refused: throttled", "throttled", "too many wrong tokens")
    timed_out = AgentUnreachableError("the handshake failed: timed out")
    channel = ScriptedChannel([throttled, timed_out])
    with pytest.raises(AgentRefusedError) as raised:
        channel._connect_with_retries(TIMING.connect_timeout_s)
    assert raised.value is throttled
    assert channel.attempts > 2  # tried again until the timeout


def test_no_agent_at_all_is_unreachable_after_the_whole_timeout() -> None:
    channel = ScriptedChannel([AgentUnreachableError("connect failed: refused")])
    started = time.monotonic()
    with pytest.raises(
        AgentUnreachableError, match=r"cannot reach an EV3 agent at 127\.0\.0\.1:8765"
    ):
        channel._connect_with_retries(TIMING.connect_timeout_s)
    assert time.monotonic() - started >= TIMING.connect_timeout_s - 0.01


def test_the_welcome_problem_names_the_agent_once() -> None:
    error = IncompatibleAgentError("welcome lacks robot (its calibration)")
    assert str(error) == (
        "the EV3 agent's welcome lacks robot (its calibration); it is an ev3_agent of another "
        "version: run the one that comes with this server"
    )
    assert error.problem == "welcome lacks robot (its calibration)"


def test_close_clears_the_error_and_refuses_requests() -> None:
    channel = ScriptedChannel([busy()])
    channel.last_error = "reconnecting: connect failed"
    channel.close()
    assert channel.closed and channel.last_error is None and not channel.connected
    with pytest.raises(LinkError, match="closed"):
        channel.request({"type": "status"})
