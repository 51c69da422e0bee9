"""The token gate: wrong tokens are slowed down, bursts logged once, right tokens never refused.

A fake clock whose sleep advances it makes the delays instant; the same behaviour over
real TCP and real time is in tests/security/test_agent_security.py.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import pytest

AGENT_DIR = Path(__file__).resolve().parents[3] / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_auth  # noqa: E402
from agent_auth import ACCEPTED, THROTTLED, WRONG, TokenGate, failure_delay_s  # noqa: E402

TOKEN = "the-right-token"
PEER = ("192.0.2.7", 40000)


class FakeClock:
    """time.monotonic and time.sleep for the gate: sleeping moves the clock on."""

    def __init__(self) -> None:
        self.now_s = 1000.0
        self.sleeps_s: list[float] = []

    def clock_s(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.sleeps_s.append(seconds)
        self.now_s += seconds


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def gate(clock: FakeClock) -> TokenGate:
    return TokenGate(TOKEN, clock_s=clock.clock_s, sleep=clock.sleep)


def test_the_delay_doubles_per_wrong_token_up_to_the_cap() -> None:
    delays = [failure_delay_s(n) for n in range(8)]
    assert delays == [0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 4.0, 4.0]
    assert failure_delay_s(10**6) == agent_auth.MAX_DELAY_S  # no overflow


def test_a_right_token_is_accepted_at_once(gate: TokenGate, clock: FakeClock) -> None:
    assert gate.check(TOKEN, PEER) == ACCEPTED
    assert sum(clock.sleeps_s) == 0.0


def test_each_wrong_token_waits_longer_before_its_refusal(
    gate: TokenGate, clock: FakeClock
) -> None:
    took_s = []
    for _ in range(6):
        start_s = clock.now_s
        assert gate.check("guess", PEER) == WRONG
        took_s.append(clock.now_s - start_s)
    assert took_s == [0.25, 0.5, 1.0, 2.0, 4.0, 4.0]
    assert gate.failures == 6


def test_a_right_token_after_wrong_ones_waits_its_turn_then_works(
    gate: TokenGate, clock: FakeClock
) -> None:
    for _ in range(5):
        gate.check("guess", PEER)
    assert gate.check(TOKEN, PEER) == ACCEPTED  # the wrong ones' delays have passed meanwhile
    assert clock.sleeps_s[-1] == 4.0  # the last refusal's delay, not the right token's


def test_parallel_guesses_are_spaced_and_the_excess_refused_unchecked(
    gate: TokenGate, clock: FakeClock
) -> None:
    """Attempts arriving together take turns one delay apart; beyond MAX_DELAY_S: throttled."""
    for _ in range(5):
        gate.check("guess", PEER)  # now the delay is 4 s
    now_s = clock.now_s
    waits = [gate._reserve(now_s) for _ in range(3)]  # three hellos at the same instant
    assert waits == [0.0, 4.0, None]
    assert gate.check(TOKEN, PEER) == THROTTLED  # not even a right token jumps the queue


def test_a_parallel_burst_at_a_calm_gate_is_spaced_too(gate: TokenGate, clock: FakeClock) -> None:
    waits = [gate._reserve(clock.now_s) for _ in range(30)]
    checked = [w for w in waits if w is not None]
    assert checked == [0.25 * i for i in range(17)]  # 0 to 4 s, a quarter second apart
    assert waits.count(None) == 13


def test_the_brake_forgets_after_a_quiet_minute(gate: TokenGate, clock: FakeClock) -> None:
    for _ in range(5):
        gate.check("guess", PEER)
    clock.now_s += agent_auth.FORGET_AFTER_S
    assert gate.failures == 0
    start_s = clock.now_s
    assert gate.check("guess", PEER) == WRONG
    assert clock.now_s - start_s == agent_auth.FIRST_DELAY_S


def test_a_burst_is_logged_when_it_starts_and_when_it_is_over(
    gate: TokenGate, clock: FakeClock, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="ev3_agent"):
        for port in range(50):
            gate.check(f"guess-{port}", ("192.0.2.7", port))
        assert len(caplog.records) == 1
        assert "wrong token from 192.0.2.7" in caplog.records[0].getMessage()
        assert "guess" not in caplog.records[0].getMessage()  # a guess may be a mistyped token
        clock.now_s += agent_auth.FORGET_AFTER_S
        gate.forget_expired()
        gate.forget_expired()
    assert len(caplog.records) == 2
    summary = caplog.records[1].getMessage()
    assert "50 wrong tokens" in summary and "192.0.2.7" in summary


def test_the_comparison_is_constant_time_by_hmac(monkeypatch: pytest.MonkeyPatch) -> None:
    compared = []

    def compare_digest(a: bytes, b: bytes) -> bool:
        compared.append((a, b))
        return a == b

    monkeypatch.setattr(agent_auth.hmac, "compare_digest", compare_digest)
    assert TokenGate(TOKEN).check(TOKEN, PEER) == ACCEPTED
    assert compared == [(TOKEN.encode(), TOKEN.encode())]
