"""The EV3 agent under hostile input, as a client sends it: raw TCP on 127.0.0.1, sim hardware.

What the security review found, each checked from the outside: short tokens are refused at
start (and none means a random one), wrong tokens are slowed down (lower bounds on time
only: a slow machine must not fail these), absurd numbers in commands are refused by name
and move nothing, a wild ``seq`` does not wedge the command stream, and the agent says
where it listens.
"""

from __future__ import annotations

import concurrent.futures
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support import agent_peers

ROOT = Path(__file__).resolve().parents[2]
AGENT_DIR = ROOT / "ev3_agent"
TOKEN = "security-test-token"
import agent_auth  # noqa: E402  (on the path: tests.support.agent_peers puts it there)
import agent_protocol  # noqa: E402

# --- helpers ---------------------------------------------------------------------------------


class InProcessAgent(agent_peers.InProcessAgent):
    """The real agent with simulated hardware, fast, with this module's token."""

    def __init__(self) -> None:
        super().__init__(TOKEN, sim_speed=20.0)


@pytest.fixture
def agent() -> Iterator[InProcessAgent]:
    running = InProcessAgent()
    yield running
    running.close()


class RawClient(agent_peers.RawClient):
    def __init__(self, port: int) -> None:
        super().__init__(port, TOKEN, timeout_s=10.0)


def reply_to(client: RawClient, seq: int) -> dict[str, Any]:
    """The terminal reply for ``seq`` (acks and telemetry skipped)."""
    return client.recv_until(lambda m: m.get("seq") == seq and m["type"] != "ack")


def start_agent_process(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """The agent as a user starts it, in sim mode, on a free port of 127.0.0.1 by default."""
    command = [
        sys.executable,
        str(AGENT_DIR / "ev3_agent.py"),
        "--hardware",
        "sim",
        "--world",
        str(ROOT / "sim_worlds" / "arena.yaml"),
        "--port",
        "0",
        "--log-level",
        "WARNING",
        *args,
    ]
    clean = {k: v for k, v in os.environ.items() if k != "EV3_AGENT_TOKEN"}
    clean.update(env or {})
    return subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=clean
    )


def stop(process: subprocess.Popen[str]) -> str:
    """End the agent; returns the rest of what it wrote to stderr."""
    if process.poll() is None:
        process.terminate()
    _, stderr = process.communicate(timeout=10)
    return stderr


def listening_line(process: subprocess.Popen[str]) -> str:
    assert process.stdout is not None
    line = process.stdout.readline()
    assert line.startswith("LISTENING "), f"the agent did not start: {line!r}"
    return line


# --- tokens at start-up ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "env"),
    [
        (("--host", "127.0.0.1", "--token", "a"), None),
        (("--host", "127.0.0.1"), {"EV3_AGENT_TOKEN": "short-token"}),  # 11 characters
    ],
    ids=["flag", "environment"],
)
def test_a_short_token_is_refused_at_start_saying_how_to_make_one(
    args: tuple[str, ...], env: dict[str, str] | None
) -> None:
    process = start_agent_process(*args, env=env)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 2
    assert "LISTENING" not in stdout
    assert "at least 12 characters" in stderr
    assert "base64.urlsafe_b64encode(os.urandom(18))" in stderr  # how to make one


def test_without_a_token_the_agent_makes_one_prints_it_once_and_only_it_works() -> None:
    process = start_agent_process("--host", "127.0.0.1")
    try:
        port = int(listening_line(process).split()[1])
        assert process.stderr is not None
        printed = []
        while not printed:
            line = process.stderr.readline()
            assert line, "the agent printed no token"
            printed = re.findall(r"^ {4}([A-Za-z0-9_-]{24})$", line.rstrip("\n"))
        token = printed[0]

        wrong = RawClient(port)
        reply = wrong.hello(token="not-" + token)
        assert reply is not None and reply["code"] == "bad_token"
        wrong.close()
        right = RawClient(port)
        welcome = right.hello(token=token)
        assert welcome is not None and welcome["type"] == "welcome"
        right.close()
    finally:
        rest = stop(process)
    assert token not in rest  # once: not repeated in later log lines


# --- the listening address -------------------------------------------------------------------


def test_the_agent_says_where_it_listens_and_warns_off_loopback() -> None:
    loopback = start_agent_process("--host", "127.0.0.1", "--token", TOKEN)
    everywhere = start_agent_process("--host", "0.0.0.0", "--token", TOKEN)
    try:
        assert listening_line(loopback).split()[2:] == ["on", "127.0.0.1"]
        assert listening_line(everywhere).split()[2:] == ["on", "0.0.0.0"]
    finally:
        quiet = stop(loopback)
        warning = stop(everywhere)
    assert "can drive the robot" not in quiet
    assert "every network this brick is on" in warning
    assert "anyone there who has the token can drive the robot" in warning


# --- wrong tokens ----------------------------------------------------------------------------


def test_wrong_tokens_get_slower_and_the_right_one_still_works(agent: InProcessAgent) -> None:
    for attempt in range(1, 5):
        client = RawClient(agent.port)
        start_s = time.monotonic()
        reply = client.hello(token=f"guess-number-{attempt}")
        took_s = time.monotonic() - start_s
        assert reply is not None and reply["code"] == "bad_token"
        assert client.recv() is None  # and the connection is closed
        client.close()
        # The designed delay, 0.25 s doubling: a lower bound only.
        assert took_s >= agent_auth.failure_delay_s(attempt), (attempt, took_s)
    assert agent_auth.failure_delay_s(4) == 2.0

    client = RawClient(agent.port)
    welcome = client.hello()
    assert welcome is not None and welcome["type"] == "welcome"
    client.send({"type": "status", "seq": 1})
    assert reply_to(client, 1)["type"] == "status"
    client.close()


def test_parallel_guesses_are_checked_one_at_a_time_and_the_excess_refused(
    agent: InProcessAgent,
) -> None:
    """Many connections at once do not multiply the guessing rate: checks are spaced by at
    least the first delay, and those that would queue beyond the longest delay are refused
    unchecked."""
    attempts = 24
    clients = [RawClient(agent.port) for _ in range(attempts)]
    arrived_s: list[tuple[float, str]] = []

    def answer(client: RawClient) -> None:
        reply = client.recv(timeout_s=20.0)
        assert reply is not None and reply["type"] == "error"
        arrived_s.append((time.monotonic(), str(reply["code"])))

    start_s = time.monotonic()
    for number, client in enumerate(clients):
        hello = {"type": "hello", "version": 1, "token": f"guess-{number}", "client_id": "g"}
        client.send(hello)
    with concurrent.futures.ThreadPoolExecutor(attempts) as pool:
        for result in [pool.submit(answer, client) for client in clients]:
            result.result()
    for client in clients:
        client.close()

    codes = [code for _, code in arrived_s]
    assert set(codes) == {"bad_token", "throttled"}, codes
    refusals_s = sorted(t - start_s for t, code in arrived_s if code == "bad_token")
    for k, refused_s in enumerate(refusals_s):  # the k-th check came k quarter-seconds in
        assert refused_s >= k * agent_auth.FIRST_DELAY_S, (k, refusals_s)

    client = RawClient(agent.port)  # the right token waits its turn (at most 4 s), then works
    welcome = client.hello()
    assert welcome is not None and welcome["type"] == "welcome"
    client.close()


# --- numbers out of bounds -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "code", "bound"),
    [
        (b'{"type": "move", "seq": 1, "distance_m": 1e308}', "out_of_range", "|distance_m| <= 5 m"),
        (b'{"type": "move", "seq": 1, "distance_m": NaN}', "out_of_range", "|distance_m| <= 5 m"),
        (b'{"type": "move", "seq": 1, "distance_m": 1e999}', "out_of_range", "|distance_m| <= 5 m"),
        (
            b'{"type": "move", "seq": 1, "distance_m": "1e308"}',
            "bad_message",
            "|distance_m| <= 5 m",
        ),
        (
            b'{"type": "rotate", "seq": 1, "angle_deg": -1e308}',
            "out_of_range",
            "|angle_deg| <= 1080 deg",
        ),
        (
            b'{"type": "rotate", "seq": 1, "angle_deg": 90, "speed_deg_per_s": 1e308}',
            "out_of_range",
            "speed_deg_per_s <= 1080 deg/s",
        ),
        (
            b'{"type": "move", "seq": 1, "distance_m": 1, "speed_m_per_s": 1e-300}',
            "out_of_range",
            "the limit is 60 s",
        ),
        (
            b'{"type": "drive", "seq": 1, "left_deg_per_s": 1e308, "right_deg_per_s": 0}',
            "out_of_range",
            "|left_deg_per_s| <= 900 deg/s",
        ),
    ],
    ids=[
        "distance-1e308",
        "distance-nan",
        "distance-infinity",
        "distance-string",
        "angle-minus-1e308",
        "turn-speed-1e308",
        "move-for-years",
        "drive-1e308",
    ],
)
def test_a_command_out_of_bounds_is_refused_naming_the_bound_and_moves_nothing(
    agent: InProcessAgent, line: bytes, code: str, bound: str
) -> None:
    client = RawClient(agent.port)
    client.hello()
    before = agent.pose()
    client.send(line + b"\n")
    reply = reply_to(client, 1)
    assert reply["type"] == "error" and reply["code"] == code, reply
    assert bound in reply["message"], reply["message"]
    time.sleep(0.2)  # long enough for a started motor to have turned
    assert agent.pose() == before
    assert not agent.hardware.is_moving()
    # The agent goes on: a sane move right after runs.
    client.send({"type": "move", "seq": 2, "distance_m": 0.02})
    assert reply_to(client, 2)["type"] == "done"
    assert agent.pose()[1] != before[1]
    client.close()


# --- sequence numbers ------------------------------------------------------------------------


def test_a_wild_seq_is_refused_and_later_commands_still_run(agent: InProcessAgent) -> None:
    client = RawClient(agent.port)
    client.hello()
    client.send({"type": "status", "seq": 5})
    assert reply_to(client, 5)["type"] == "status"

    wild = 10**18
    client.send({"type": "move", "seq": wild, "distance_m": 0.02})
    refused = reply_to(client, wild)
    assert refused["type"] == "error" and refused["code"] == "bad_seq"
    assert "window" in refused["message"]
    assert str(5 + agent_protocol.SEQ_WINDOW) in refused["message"]
    time.sleep(0.2)
    assert agent.hardware.encoder_counts() == (0, 0)  # not run either

    before = agent.pose()
    client.send({"type": "move", "seq": 6, "distance_m": 0.02})
    ack = client.recv_until(lambda m: m["type"] == "ack")
    assert ack == {"type": "ack", "seq": 6, "duplicate": False}
    assert reply_to(client, 6)["type"] == "done"
    assert agent.pose()[1] != before[1]

    # A retransmit of a recent seq is still a duplicate: acknowledged, not applied.
    after = agent.pose()
    client.send({"type": "move", "seq": 6, "distance_m": 0.02})
    ack = client.recv_until(lambda m: m["type"] == "ack")
    assert ack == {"type": "ack", "seq": 6, "duplicate": True}
    client.send({"type": "status", "seq": 7})
    assert reply_to(client, 7)["type"] == "status"
    assert agent.pose() == after
    client.close()

    # The wild seq did not become the high-water mark a reconnect is told about.
    again = RawClient(agent.port)
    welcome = again.hello()
    assert welcome is not None and welcome["last_seq"] == 7
    again.close()
