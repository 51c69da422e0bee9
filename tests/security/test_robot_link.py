"""The server's robot link under attack (backend/service/robot_targets.py, docs/security.md):
EV3 sessions as a port scanner, as a token guesser, against peers that are not agents.

Every peer here is a real TCP listener of this test on 127.0.0.0/8 (the whole block is
loopback on Linux); no traffic leaves it, and names are resolved by fake resolvers.
Times are checked as lower bounds only: a slow machine must not fail these.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import socket
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.cli import serve
from backend.links.agent_channel import LineTooLongError, _LineReader
from backend.service.app import create_app
from backend.service.config import ServiceSettings
from backend.service.errors import ServiceError
from backend.service.robot_targets import (
    DEFAULT_EV3_NETWORKS,
    RobotTargets,
    WrongTokenBrake,
    unreachable_text,
    wrong_token_text,
)
from tests.support.agent_peers import Script, fake_agent

LOOPBACK_URL = "http://127.0.0.1"
TOKEN = "robot-link-test-token"
TIMEOUT_S = 1.0  # the EV3 connect timeout in these tests: every failure takes this long
ROBOT = {
    "wheel_diameter_m": 0.056,
    "axle_track_m": 0.12,
    "robot_radius_m": 0.07,
    "counts_per_rev": 360,
    "sensor": "ir",
    "turret_angles_deg": [-90.0 + 5.0 * i for i in range(36)],
}
WELCOME = {"type": "welcome", "version": 1, "agent_id": "fake", "last_seq": 0, "robot": ROBOT}


def read_line(conn: socket.socket) -> bytes:
    conn.settimeout(5.0)
    data = b""
    while not data.endswith(b"\n"):
        chunk = conn.recv(4096)
        if not chunk:
            break
        data += chunk
    return data


def send(message: dict[str, Any]) -> bytes:
    return (json.dumps(message) + "\n").encode()


def serve_like_an_agent(conn: socket.socket) -> None:
    """Welcome, then pong the pings and finish every command: enough for a session."""
    read_line(conn)
    conn.sendall(send(WELCOME))
    buffer = b""
    while chunk := conn.recv(65536):
        buffer += chunk
        while b"\n" in buffer:
            line, buffer = buffer.split(b"\n", 1)
            message = json.loads(line)
            if message["type"] == "ping":
                conn.sendall(send({"type": "pong"}))
            elif "seq" in message:
                conn.sendall(send({"type": "done", "seq": message["seq"], "result": "ok"}))


def answer_hello_with(data: bytes, *, then_close: bool = True) -> Script:
    def script(conn: socket.socket) -> None:
        read_line(conn)
        conn.sendall(data)
        if not then_close:
            time.sleep(10)

    return script


def app_client(tmp_path: Path, **settings: Any) -> TestClient:
    settings.setdefault("ev3_connect_timeout_s", TIMEOUT_S)
    app = create_app(tmp_path / "data", tmp_path / "none", settings=ServiceSettings(**settings))
    return TestClient(app, base_url=LOOPBACK_URL)


def ev3_body(host: str, port: int, token: str = TOKEN) -> dict[str, Any]:
    return {"source": "ev3", "host": host, "port": port, "token": token, "policy": "teleop"}


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


# --- the networks rule: no port scanner ------------------------------------------------------


def test_a_host_outside_the_allowed_networks_is_refused_and_never_contacted(
    tmp_path: Path,
) -> None:
    with (
        fake_agent(serve_like_an_agent, host="127.0.0.3") as outside,
        app_client(tmp_path, ev3_networks=("127.0.0.2/32",)) as client,
    ):
        reply = client.post("/api/sessions", json=ev3_body("127.0.0.3", outside.port))
        assert reply.status_code == 422
        refusal = reply.json()["detail"]
        assert "allowed networks" in refusal and "127.0.0.2/32" in refusal
        assert "--ev3-networks" in refusal
        # The same words whether or not anything listens there: a closed port, a free one.
        for port in (free_port("127.0.0.3"), 1):
            again = client.post("/api/sessions", json=ev3_body("127.0.0.3", port))
            assert (again.status_code, again.json()["detail"]) == (422, refusal)
        assert outside.accepted == 0
        # Inside the rule the attempt is made: a free port on 127.0.0.2 is merely unreachable.
        port = free_port("127.0.0.2")
        inside = client.post("/api/sessions", json=ev3_body("127.0.0.2", port))
        assert inside.status_code == 502
        assert inside.json()["detail"] == unreachable_text("127.0.0.2", port)
        assert client.get("/api/sessions").json() == []


def fake_resolver(*addresses: str) -> Callable[[str, int], list[tuple[Any, ...]]]:
    """getaddrinfo for one name that resolves to ``addresses`` (no DNS is asked)."""

    def resolve(host: str, port: int) -> list[tuple[Any, ...]]:
        infos: list[tuple[Any, ...]] = []
        for address in addresses:
            if ":" in address:
                infos.append((socket.AF_INET6, socket.SOCK_STREAM, 6, "", (address, port, 0, 0)))
            else:
                infos.append((socket.AF_INET, socket.SOCK_STREAM, 6, "", (address, port)))
        return infos

    return resolve


def test_every_address_a_name_resolves_to_must_be_allowed() -> None:
    targets = RobotTargets(("127.0.0.0/8",), resolve=fake_resolver("127.0.0.5", "93.184.215.14"))
    with pytest.raises(ServiceError) as refused:
        targets.check("brick.example", 8765)
    assert refused.value.status == 422 and "--ev3-networks" in refused.value.detail
    targets = RobotTargets(("127.0.0.0/8",), resolve=fake_resolver("127.0.0.5", "127.0.0.6"))
    target = targets.check("brick.example", 8765)
    assert [sockaddr for _, sockaddr in target.addresses] == [
        ("127.0.0.5", 8765),
        ("127.0.0.6", 8765),
    ]
    nowhere = RobotTargets(("127.0.0.0/8",), resolve=fake_resolver())
    with pytest.raises(ServiceError, match="allowed networks"):
        nowhere.check("empty.example", 8765)


def test_the_default_networks_are_where_bricks_live() -> None:
    rule = RobotTargets(DEFAULT_EV3_NETWORKS)
    for allowed in (
        "127.0.0.1",
        "127.9.9.9",
        "::1",
        "169.254.12.3",
        "fe80::1%lo",
        "10.1.2.3",
        "172.20.0.5",
        "192.168.0.42",
        "fd12:3456::1",
        "::ffff:192.168.0.42",  # IPv4-mapped: judged as the IPv4 address
    ):
        assert rule.allows(allowed), allowed
    for refused in (
        "0.0.0.0",
        "::",
        "8.8.8.8",
        "172.32.0.1",
        "100.64.0.1",
        "224.0.0.1",
        "2001:db8::1",
        "::ffff:8.8.8.8",
        "not-an-address",
    ):
        assert not rule.allows(refused), refused


def test_the_name_is_resolved_once_and_only_the_checked_address_is_contacted(
    tmp_path: Path,
) -> None:
    """DNS rebinding: a second resolution could point elsewhere, so there is none."""
    answers = iter(["127.0.0.2", "127.0.0.3"])  # checked once; a second answer would differ
    calls: list[str] = []

    def rebinding(host: str, port: int) -> list[tuple[Any, ...]]:
        calls.append(host)
        return fake_resolver(next(answers))(host, port)

    with (
        fake_agent(serve_like_an_agent, host="127.0.0.2") as checked,
        fake_agent(serve_like_an_agent, host="127.0.0.3", port=checked.port) as rebound,
        app_client(tmp_path, ev3_networks=("127.0.0.2/32",)) as client,
    ):
        client.app.state.sessions.robot_targets._resolve = rebinding  # type: ignore[attr-defined]
        reply = client.post("/api/sessions", json=ev3_body("brick.test", checked.port))
        assert reply.status_code == 201, reply.text
        session_id = reply.json()["id"]
        assert calls == ["brick.test"] and checked.accepted == 1
        # A reset opens the link again: to the same checked address, with no new lookup.
        reset = client.post(f"/api/sessions/{session_id}/control", json={"action": "reset"})
        assert reset.status_code == 200, reset.text
        assert calls == ["brick.test"] and checked.accepted == 2 and rebound.accepted == 0
        robot = client.get(f"/api/sessions/{session_id}/robot").json()
        assert robot["host"] == "brick.test"
        assert client.delete(f"/api/sessions/{session_id}").status_code == 204


def test_a_host_name_that_does_not_resolve_or_is_absurdly_long_is_422(tmp_path: Path) -> None:
    def no_such_name(host: str, port: int) -> list[tuple[Any, ...]]:
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    with app_client(tmp_path) as client:
        client.app.state.sessions.robot_targets._resolve = no_such_name  # type: ignore[attr-defined]
        for host in ("no-such-host.invalid", "a" * 100_000):
            reply = client.post("/api/sessions", json=ev3_body(host, 8765))
            assert reply.status_code == 422, reply.text


# --- one sentence for every peer that is not an agent ----------------------------------------


def silent(conn: socket.socket) -> None:
    read_line(conn)
    time.sleep(3 * TIMEOUT_S)


def reset_at_once(conn: socket.socket) -> None:
    conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    conn.close()  # an RST instead of a FIN


def closed_in_handshake(conn: socket.socket) -> None:
    read_line(conn)
    conn.close()


def ssh_banner(conn: socket.socket) -> None:
    conn.sendall(b"SSH-2.0-OpenSSH_9.6p1 Ubuntu-3ubuntu13\r\n")
    time.sleep(3 * TIMEOUT_S)


def endless_line(conn: socket.socket) -> None:
    read_line(conn)
    chunk = b"x" * 65536
    for _ in range(8 * 16):  # 8 MiB, no newline
        conn.sendall(chunk)


PEERS: dict[str, Script | None] = {
    "refused": None,  # nothing listens
    "silent": silent,
    "reset": reset_at_once,
    "closed_in_handshake": closed_in_handshake,
    "ssh_banner": ssh_banner,
    "http_answer": answer_hello_with(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n"),
    "json_not_an_object": answer_hello_with(b"[1, 2, 3]\n"),
    "json_not_a_welcome": answer_hello_with(b'{"type": "banner", "server": "redis"}\n'),
    "endless_first_line": endless_line,
}


@pytest.mark.parametrize("peer", list(PEERS))
def test_every_failure_to_reach_an_agent_reads_the_same(
    tmp_path: Path, peer: str, caplog: pytest.LogCaptureFixture
) -> None:
    script = PEERS[peer]
    with contextlib.ExitStack() as stack:
        port = free_port() if script is None else stack.enter_context(fake_agent(script)).port
        client = stack.enter_context(app_client(tmp_path))
        caplog.set_level(logging.WARNING, logger="backend.service.robot_targets")
        t0 = time.monotonic()
        reply = client.post("/api/sessions", json=ev3_body("127.0.0.1", port))
        took_s = time.monotonic() - t0
        assert reply.status_code == 502
        assert reply.json()["detail"] == unreachable_text("127.0.0.1", port)
        # Refused at once or silent until the timeout: both take the whole timeout.
        assert took_s >= TIMEOUT_S - 0.05
        # The detail is for the operator: in the server's log.
        assert any(f"127.0.0.1:{port}" in r.getMessage() for r in caplog.records)
        assert client.get("/api/health").status_code == 200
        assert client.get("/api/sessions").json() == []


# --- a welcome that lacks what the server needs ----------------------------------------------


@pytest.mark.parametrize(
    ("welcome", "words"),
    [
        ({k: v for k, v in WELCOME.items() if k != "robot"}, "welcome lacks robot"),
        ({"type": "welcome", "robot": ROBOT}, "welcome lacks agent_id, last_seq"),
        ({**WELCOME, "robot": {"sensor": "ir"}}, "lacks robot.wheel_diameter_m"),
        ({**WELCOME, "robot": {**ROBOT, "sensor": "laser"}}, "no range sensor 'laser'"),
        ({**WELCOME, "robot": {**ROBOT, "axle_track_m": "wide"}}, "cannot be used"),
        ({**WELCOME, "last_seq": "many"}, "last_seq = 'many', not a count"),
    ],
)
def test_a_welcome_lacking_fields_is_a_502_in_words_and_the_server_goes_on(
    tmp_path: Path, welcome: dict[str, Any], words: str
) -> None:
    with (
        fake_agent(answer_hello_with(send(welcome), then_close=False)) as agent,
        app_client(tmp_path) as client,
    ):
        reply = client.post("/api/sessions", json=ev3_body("127.0.0.1", agent.port))
        assert reply.status_code == 502
        detail = reply.json()["detail"]
        assert words in detail and f"127.0.0.1:{agent.port}" in detail
        assert agent.accepted == 1  # not retried: another try gets the same welcome
        assert client.get("/api/health").status_code == 200
        assert client.post("/api/sessions", json={"world_id": "arena"}).status_code == 201


# --- wrong tokens: slowed down, one try at a time --------------------------------------------


def test_wrong_tokens_are_answered_ever_more_slowly_and_one_at_a_time(tmp_path: Path) -> None:
    mode = {"wrong": True}

    def agent_script(conn: socket.socket) -> None:
        if mode["wrong"]:
            read_line(conn)
            conn.sendall(send({"type": "error", "code": "bad_token", "message": "wrong token"}))
        else:
            serve_like_an_agent(conn)

    with fake_agent(agent_script) as agent, app_client(tmp_path) as client:
        body = ev3_body("127.0.0.1", agent.port, token="guess")
        for n, delay_s in enumerate((0.5, 1.0), start=1):
            t0 = time.monotonic()
            reply = client.post("/api/sessions", json=body)
            assert time.monotonic() - t0 >= delay_s
            assert reply.status_code == 502 and agent.accepted == n
            detail = reply.json()["detail"]
            assert detail == wrong_token_text("127.0.0.1", agent.port, delay_s)
            assert f"this one after {delay_s:g} s" in detail

        # While the third guess waits its 2 s, no other attempt on the host is made.
        third: list[int] = []
        worker = threading.Thread(
            target=lambda: third.append(client.post("/api/sessions", json=body).status_code)
        )
        worker.start()
        deadline = time.monotonic() + 5
        while agent.accepted < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        concurrent = client.post("/api/sessions", json={**body, "token": "another-guess"})
        assert concurrent.status_code == 429
        assert "one at a time" in concurrent.json()["detail"]
        worker.join(timeout=10)
        assert third == [502] and agent.accepted == 3

        # The right token connects straight after (the agent decides; the fake takes any),
        # and the count starts again from nothing.
        mode["wrong"] = False
        right = client.post("/api/sessions", json=ev3_body("127.0.0.1", agent.port))
        assert right.status_code == 201, right.text
        assert client.delete(f"/api/sessions/{right.json()['id']}").status_code == 204
        mode["wrong"] = True
        reply = client.post("/api/sessions", json=body)
        assert "this one after 0.5 s" in reply.json()["detail"]


def test_the_wrong_token_delay_doubles_to_8_s_per_host_and_is_forgotten() -> None:
    now = [0.0]
    slept: list[float] = []
    brake = WrongTokenBrake(clock=lambda: now[0], sleep=slept.append)
    localhost = frozenset({"127.0.0.1", "::1"})
    for _ in range(6):
        brake.enter(localhost, "localhost")
        brake.wrong_token(localhost)
        brake.leave(localhost, accepted=False)
    assert slept == [0.5, 1.0, 2.0, 4.0, 8.0, 8.0]
    # The same address under another name shares the count; another host has its own.
    assert brake.wrong_token(frozenset({"127.0.0.1"})) == 8.0
    assert brake.wrong_token(frozenset({"192.168.0.42"})) == 0.5
    # A right token forgets the count, and so do ten quiet minutes.
    brake.leave(frozenset({"127.0.0.1"}), accepted=True)
    assert brake.wrong_token(frozenset({"127.0.0.1"})) == 0.5
    now[0] += 601.0
    assert brake.wrong_token(frozenset({"192.168.0.42"})) == 0.5
    # One attempt per host at a time.
    brake.enter(localhost, "localhost")
    with pytest.raises(ServiceError) as busy:
        brake.enter(frozenset({"::1"}), "::1")
    assert busy.value.status == 429
    brake.leave(localhost, accepted=False)
    brake.enter(frozenset({"::1"}), "::1")


# --- the line reader and the flag ------------------------------------------------------------


def test_the_line_reader_splits_across_chunks_and_caps_a_line() -> None:
    reader = _LineReader(max_line_bytes=10)
    reader.feed(b'{"a"')
    assert reader.take() == []
    reader.feed(b":1}\n\n{}\nrest")
    assert reader.take() == [b'{"a":1}', b"", b"{}"]
    reader.feed(b"-of-it\n")
    assert reader.take() == [b"rest-of-it"]  # exactly 10 bytes: allowed
    reader.feed(b"0123456789")
    with pytest.raises(LineTooLongError, match="longer than"):
        reader.feed(b"A")


def test_serve_takes_ev3_networks_comma_separated_or_repeated() -> None:
    parser = argparse.ArgumentParser()
    serve.add_arguments(parser)
    args = parser.parse_args(
        ["--ev3-networks", "10.0.0.0/8, 192.168.7.0/24", "--ev3-networks", "fd00::/8"]
    )
    assert serve.ev3_networks(args.ev3_networks) == ("10.0.0.0/8", "192.168.7.0/24", "fd00::/8")
    assert serve.ev3_networks(parser.parse_args([]).ev3_networks) == DEFAULT_EV3_NETWORKS
    assert ServiceSettings().ev3_networks == DEFAULT_EV3_NETWORKS
    with pytest.raises(ValueError, match="--ev3-networks: 'brick' is not a network"):
        ServiceSettings(ev3_networks=("brick",))
