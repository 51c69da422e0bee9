"""The EV3 link and the EV3 agent together, over real TCP on 127.0.0.1, the agent in sim mode.

The agent runs either as the subprocess a user would start (the full run) or in
a thread of this process, so the safety tests can read the times of the stop
calls off its hardware layer. A small proxy between link and agent plays the
network: it can cut the connection, freeze it (a half-open link: nothing gets
through, nobody is told), or cut right before a chosen message reaches the link.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.explore.policy import run_policy
from backend.explore.registry import make_policy
from backend.links.agent_channel import ChannelTiming
from backend.links.base import LinkError
from backend.links.ev3_link import (
    AgentUnreachableError,
    AuthenticationError,
    EV3Link,
    IncompatibleAgentError,
)
from backend.sim.raycast import RayCaster
from backend.sim.world import load_world
from backend.slam.engine import SlamEngine
from backend.slam.observation import Observation
from backend.slam.settings import SlamSettings
from tests.support import agent_peers
from tests.support.agent_peers import FakeAgent, Script

ROOT = Path(__file__).resolve().parents[2]
AGENT_DIR = ROOT / "ev3_agent"
TOKEN = "s3cret-token"
STOP_BOUND_S = 0.5  # the safety requirement
DEADMAN_S = 1.0  # the agent's default: longer than STOP_BOUND_S, so only drop detection meets it


# --- helpers ---------------------------------------------------------------------------------


class InProcessAgent(agent_peers.InProcessAgent):
    """The real agent with simulated hardware, at real time, with this module's dead-man."""

    def __init__(self, world: str = "arena", **settings: Any) -> None:
        super().__init__(TOKEN, world, **{"sim_speed": 1.0, "deadman_s": DEADMAN_S, **settings})


@pytest.fixture
def agent() -> Iterator[InProcessAgent]:
    running = InProcessAgent()
    yield running
    running.close()


class Proxy:
    """A TCP relay that can cut, freeze, or cut just before a chosen agent message."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(0.2)
        self.port = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._pairs: list[dict[str, Any]] = []
        self.cut_before: bytes | None = None  # cut when an agent line contains these bytes
        self.cut_times_s: list[float] = []
        self._closed = False
        threading.Thread(target=self._accept_loop, daemon=True).start()

    def _accept_loop(self) -> None:
        while not self._closed:
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            pair = {"client": client, "upstream": upstream, "frozen": False}
            with self._lock:
                self._pairs.append(pair)
            threading.Thread(target=self._pump, args=(pair, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(pair, True), daemon=True).start()

    def _pump(self, pair: dict[str, Any], to_client: bool) -> None:
        src = pair["upstream"] if to_client else pair["client"]
        dst = pair["client"] if to_client else pair["upstream"]
        pending = b""
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                data = b""
            if not data:
                self._close_pair(pair)
                return
            if pair["frozen"]:
                continue  # a dead network: the data goes nowhere and nobody is told
            try:
                if to_client and self.cut_before is not None:
                    pending += data
                    while b"\n" in pending:
                        line, pending = pending.split(b"\n", 1)
                        if self.cut_before is not None and self.cut_before in line:
                            self.cut_before = None
                            self.cut()
                            return
                        dst.sendall(line + b"\n")
                else:
                    if pending:
                        dst.sendall(pending)
                        pending = b""
                    dst.sendall(data)
            except OSError:
                self._close_pair(pair)
                return

    def _close_pair(self, pair: dict[str, Any]) -> None:
        for key in ("client", "upstream"):
            with contextlib.suppress(OSError):
                pair[key].shutdown(socket.SHUT_RDWR)
            pair[key].close()

    def cut(self) -> float:
        """Close every relayed connection (both ends see the drop); returns the time."""
        t = time.monotonic()
        self.cut_times_s.append(t)
        with self._lock:
            pairs, self._pairs = self._pairs, []
        for pair in pairs:
            self._close_pair(pair)
        return t

    def freeze(self) -> float:
        """Stop relaying on the current connections without closing them (a half-open link)."""
        t = time.monotonic()
        with self._lock:
            for pair in self._pairs:
                pair["frozen"] = True
        return t

    def close(self) -> None:
        self._closed = True
        self._listener.close()
        self.cut()


@pytest.fixture
def proxy(agent: InProcessAgent) -> Iterator[Proxy]:
    relay = Proxy(agent.port)
    yield relay
    relay.close()


class RawClient(agent_peers.RawClient):
    def __init__(self, port: int) -> None:
        super().__init__(port, TOKEN, timeout_s=3.0)


def wait_for(condition: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


# --- a full run through the protocol -----------------------------------------------------------


@pytest.fixture
def agent_process() -> Iterator[int]:
    """The agent as a user starts it, from the project root, in sim mode."""
    command = [
        sys.executable,
        "ev3_agent/ev3_agent.py",
        "--hardware",
        "sim",
        "--world",
        "sim_worlds/labyrinth.yaml",
        "--host",
        "127.0.0.1",
        "--port",
        "0",
        "--token",
        TOKEN,
        "--sim-speed",
        "100",
        "--log-level",
        "WARNING",
    ]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        assert line.startswith("LISTENING "), f"agent did not start: {line!r}"
        yield int(line.split()[1])
    finally:
        process.terminate()
        process.wait(timeout=10)


def test_wall_following_through_the_agent_builds_a_map(agent_process: int) -> None:
    link = EV3Link("127.0.0.1", agent_process, TOKEN)
    try:
        assert link.sensor.kind == "ir" and link.sensor.beam_count == 36
        assert link.robot.wheel_diameter_m == pytest.approx(0.056)
        policy = make_policy("wall-follow", link.sensor, link.robot)
        engine = SlamEngine(link.sensor, SlamSettings.for_sensor(link.sensor, particles=20))
        observations: list[Observation] = []

        def record(observation: Observation) -> None:
            observations.append(observation)
            engine.update(observation)

        steps = run_policy(link, policy, max_steps=30, on_observation=record)
        assert steps == len(observations) >= 20
    finally:
        link.close()

    # The scans agree with the simulator's truth (IR noise is 1-2 cm; a few outliers).
    world = load_world(ROOT / "sim_worlds" / "labyrinth.yaml")
    caster = RayCaster(world)
    angles = np.asarray(link.sensor.beam_angles_rad)
    errors = []
    for observation in observations:
        assert observation.ranges_m.shape == (36,)
        assert observation.truth is not None
        x, y, theta = observation.truth
        true_m = caster.cast_rays(x, y, theta + angles, link.sensor.max_range_m)
        both = np.isfinite(true_m) & np.isfinite(observation.ranges_m)
        errors.extend(np.abs(observation.ranges_m[both] - true_m[both]))
    assert len(errors) > 100
    assert np.median(errors) < 0.02
    assert np.mean(np.asarray(errors) < 0.05) > 0.9

    # Odometry from the encoder telemetry follows the true motion (a few percent of slip).
    first, last = observations[0], observations[-1]
    assert first.odom == (0.0, 0.0, 0.0)
    truths = [o.truth for o in observations if o.truth is not None]
    travelled_true = sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(truths))
    travelled_odom = sum(
        math.dist(a.odom[:2], b.odom[:2]) for a, b in itertools.pairwise(observations)
    )
    assert travelled_true > 0.3
    assert travelled_odom == pytest.approx(travelled_true, rel=0.1)
    assert last.t > first.t

    # And SLAM made a map of walls and free space out of it.
    classes = engine.best_map().classes()
    assert (classes == 1).sum() > 50
    assert (classes == 0).sum() > 500


# --- authentication and malformed input ------------------------------------------------------


def test_a_wrong_token_is_refused_and_the_connection_closed(agent: InProcessAgent) -> None:
    client = RawClient(agent.port)
    reply = client.hello(token="wrong")
    assert reply is not None and reply["type"] == "error" and reply["code"] == "bad_token"
    assert client.recv() is None  # closed
    client.close()

    client = RawClient(agent.port)
    client.send({"type": "move", "seq": 1, "distance_m": 0.5})  # no hello first
    reply = client.recv()
    assert reply is not None and reply["code"] == "not_authenticated"
    assert client.recv() is None
    client.close()
    assert agent.hardware.encoder_counts() == (0, 0)  # nothing moved

    with pytest.raises(AuthenticationError, match="bad_token"):
        EV3Link("127.0.0.1", agent.port, "wrong", timing=ChannelTiming(connect_timeout_s=2.0))

    link = EV3Link("127.0.0.1", agent.port, TOKEN)  # the agent still serves the right token
    assert link.connected
    link.close()


def test_malformed_lines_get_an_error_and_the_agent_survives(agent: InProcessAgent) -> None:
    client = RawClient(agent.port)
    welcome = client.hello()
    assert welcome is not None and welcome["type"] == "welcome" and welcome["version"] == 1
    cases = [
        (b"this is not json\n", "bad_json"),
        (b"\xff\xfe\xfd\n", "bad_json"),
        (b"[1, 2, 3]\n", "bad_message"),
        (b'{"seq": 3}\n', "bad_message"),
        (b'{"type": "fly", "seq": 4}\n', "unknown_type"),
        (b'{"type": "move", "seq": 5}\n', "bad_message"),
        (b'{"type": "move", "seq": 6, "distance_m": "far"}\n', "bad_message"),
        (b'{"type": "drive", "left_deg_per_s": 100, "right_deg_per_s": 100}\n', "bad_message"),
        (b'{"type": "rotate", "seq": 7, "angle_deg": 90, "speed_deg_per_s": -5}\n', "bad_message"),
        (b"x" * 70000 + b"\n", "line_too_long"),
    ]
    for line, code in cases:
        client.send(line)
        reply = client.recv()
        assert reply is not None, f"connection closed after {line[:40]!r}"
        assert reply["type"] == "error" and reply["code"] == code, (line[:40], reply)
        assert reply["message"]
    # Out of range: a valid message, refused before any motor turns.
    client.send({"type": "drive", "seq": 8, "left_deg_per_s": 5000, "right_deg_per_s": 0})
    assert client.recv_until(lambda m: m["type"] == "ack")["seq"] == 8
    refused = client.recv_until(lambda m: m.get("seq") == 8)
    assert refused["type"] == "error" and refused["code"] == "out_of_range"
    # Still alive on the same connection, and nothing moved.
    client.send({"type": "ping"})
    assert client.recv_until(lambda m: m["type"] == "pong")
    client.send({"type": "status", "seq": 9})
    status = client.recv_until(lambda m: m["type"] == "status")
    assert status["seq"] == 9 and status["battery_v"] > 0
    assert agent.hardware.encoder_counts() == (0, 0)
    client.close()
    link = EV3Link("127.0.0.1", agent.port, TOKEN)
    link.move(0.05)
    assert link.odometry_pose.x == pytest.approx(0.05, abs=0.01)
    link.close()


def test_one_controller_at_a_time(agent: InProcessAgent) -> None:
    first = EV3Link("127.0.0.1", agent.port, TOKEN)
    try:
        second = RawClient(agent.port)
        reply = second.hello(client_id="someone-else")
        assert reply is not None and reply["code"] == "busy"
        assert second.recv() is None
        second.close()
        assert first.status().hardware == "sim"  # the first controller is undisturbed
    finally:
        first.close()


def test_duplicate_commands_are_acknowledged_but_not_applied(agent: InProcessAgent) -> None:
    client = RawClient(agent.port)
    client.hello()
    move = {"type": "move", "seq": 1, "distance_m": 0.05}
    client.send(move)
    client.recv_until(lambda m: m["type"] == "done" and m["seq"] == 1)
    counts = agent.hardware.encoder_counts()
    client.send(move)
    ack = client.recv_until(lambda m: m["type"] == "ack")
    assert ack["duplicate"] is True
    client.send({"type": "status", "seq": 2})
    client.recv_until(lambda m: m["type"] == "status")
    assert agent.hardware.encoder_counts() == counts
    client.close()


# --- safety ----------------------------------------------------------------------------------


def test_cutting_the_connection_mid_drive_stops_the_motors_within_half_a_second(
    agent: InProcessAgent, proxy: Proxy
) -> None:
    link = EV3Link("127.0.0.1", proxy.port, TOKEN, timing=ChannelTiming(reconnect_timeout_s=0.5))
    try:
        link.drive(200.0, 200.0)
        assert wait_for(lambda: agent.hardware.encoder_counts()[0] > 20)
        assert agent.hardware.is_moving()
        t_cut = proxy.cut()
        assert wait_for(lambda: bool(agent.stops_after(t_cut)), timeout_s=2.0)
        assert agent.stops_after(t_cut)[0] - t_cut < STOP_BOUND_S
        assert not agent.hardware.is_moving()
        counts = agent.hardware.encoder_counts()
        time.sleep(0.2)
        assert agent.hardware.encoder_counts() == counts  # it really stands still
        # The link notices, reconnects through the proxy and says so.
        assert wait_for(lambda: link.reconnect_count == 1 and link.connected)
        assert link.last_stop_reason == "disconnect"
    finally:
        link.close()


def test_a_silent_half_open_link_stops_the_motors_by_the_dead_man(
    agent: InProcessAgent, proxy: Proxy
) -> None:
    link = EV3Link("127.0.0.1", proxy.port, TOKEN, timing=ChannelTiming(liveness_timeout_s=5.0))
    try:
        link.drive(150.0, -150.0)
        time.sleep(1.5 * DEADMAN_S)  # the link's pings keep the drive alive
        assert agent.hardware.is_moving()
        t_freeze = proxy.freeze()
        assert wait_for(lambda: bool(agent.stops_after(t_freeze)), timeout_s=3.0)
        stopped_after_s = agent.stops_after(t_freeze)[0] - t_freeze
        # The last ping got through at most one ping interval before the freeze.
        assert DEADMAN_S - link.channel.timing.ping_interval_s - 0.05 <= stopped_after_s
        assert stopped_after_s < DEADMAN_S + STOP_BOUND_S
        assert not agent.hardware.is_moving()
    finally:
        proxy.cut()  # so that closing does not wait for the frozen link
        link.close()


def test_a_client_that_stops_talking_mid_drive_is_stopped_by_the_dead_man(
    agent: InProcessAgent,
) -> None:
    client = RawClient(agent.port)
    client.hello()
    client.send({"type": "drive", "seq": 1, "left_deg_per_s": 100, "right_deg_per_s": 100})
    t_last = time.monotonic()
    client.recv_until(lambda m: m["type"] == "done")
    assert agent.hardware.is_moving()
    stopped = client.recv_until(lambda m: m["type"] == "stopped", timeout_s=3.0)
    assert stopped["reason"] == "deadman"
    stop_s = agent.stops_after(t_last)[0] - t_last
    assert DEADMAN_S <= stop_s < DEADMAN_S + STOP_BOUND_S
    client.close()


def test_an_exception_in_the_hardware_stops_the_motors_and_the_agent_goes_on(
    agent: InProcessAgent, monkeypatch: pytest.MonkeyPatch
) -> None:
    hardware = agent.hardware
    real_run = hardware.run_for_degrees

    def broken_run(*args: Any) -> str:
        hardware.drive(100.0, 100.0)  # the motors were started, then the driver failed
        raise OSError("tacho-motor motor0 vanished")

    monkeypatch.setattr(hardware, "run_for_degrees", broken_run)
    hardware.sim_speed = 20.0
    link = EV3Link("127.0.0.1", agent.port, TOKEN)
    try:
        t_call = time.monotonic()
        with pytest.raises(LinkError, match="vanished"):
            link.move(0.1)
        assert agent.stops_after(t_call) and not hardware.is_moving()
        monkeypatch.setattr(hardware, "run_for_degrees", real_run)
        link.move(0.05)  # the same connection still works
        assert link.scan().ranges_m.shape == (36,)
    finally:
        link.close()


# --- reconnects: nothing lost, nothing twice ---------------------------------------------------


def test_a_scan_cut_off_on_its_way_is_replayed_once_after_the_reconnect(
    agent: InProcessAgent, proxy: Proxy
) -> None:
    agent.hardware.sim_speed = 20.0
    link = EV3Link("127.0.0.1", proxy.port, TOKEN)
    try:
        first = link.scan()
        assert agent.hardware.scan_count == 1
        proxy.cut_before = b'"type":"scan"'  # the agent finishes the scan; the link misses it
        second = link.scan()
        assert proxy.cut_times_s, "the proxy never cut"
        assert link.reconnect_count == 1
        assert agent.hardware.scan_count == 2  # taken once, delivered once, not re-taken
        third = link.scan()
        assert agent.hardware.scan_count == 3
        assert first.t < second.t < third.t
        assert link.telemetry_gaps == 0
    finally:
        link.close()


def test_a_move_whose_reply_is_lost_is_not_driven_twice(
    agent: InProcessAgent, proxy: Proxy
) -> None:
    agent.hardware.sim_speed = 20.0
    link = EV3Link("127.0.0.1", proxy.port, TOKEN)
    try:
        link.move(0.1)
        one_move = agent.hardware.encoder_counts()
        proxy.cut_before = b'"type":"done"'
        link.move(0.1)
        assert link.reconnect_count == 1
        two_moves = agent.hardware.encoder_counts()
        assert two_moves[0] == pytest.approx(2 * one_move[0], abs=2)
        # Odometry saw every encoder sample exactly once, replayed ones included.
        observation = link.scan()
        assert observation.odom.x == pytest.approx(0.2, abs=0.01)
        assert link.interrupted_count == 0
        # A message seen before (an old aseq) is skipped, whatever it says.
        link.channel._handle_line(b'{"type": "odom", "aseq": 1, "counts": [0, 0], "t": 0.0}')
        assert link.odometry_pose == observation.odom
    finally:
        link.close()


def test_a_scan_interrupted_by_a_drop_is_taken_again_not_half_used(
    agent: InProcessAgent, proxy: Proxy
) -> None:
    link = EV3Link("127.0.0.1", proxy.port, TOKEN)  # real time: a scan takes about 4.7 s
    try:
        result: list[Observation] = []
        worker = threading.Thread(target=lambda: result.append(link.scan()))
        worker.start()
        time.sleep(0.5)
        t_cut = proxy.cut()
        assert wait_for(lambda: bool(agent.stops_after(t_cut)), timeout_s=2.0)
        assert agent.stops_after(t_cut)[0] - t_cut < STOP_BOUND_S
        agent.hardware.sim_speed = 50.0  # let the retried scan finish quickly
        worker.join(timeout=10)
        assert len(result) == 1 and result[0].ranges_m.shape == (36,)
        assert agent.hardware.scan_count == 1  # the cut one was never counted or delivered
    finally:
        link.close()


def test_a_restarted_agent_is_noticed_and_odometry_goes_on_without_a_jump(
    agent: InProcessAgent, proxy: Proxy
) -> None:
    agent.hardware.sim_speed = 20.0
    changes: list[tuple[bool, str | None]] = []
    link = EV3Link(
        "127.0.0.1",
        proxy.port,
        TOKEN,
        on_connection_change=lambda up, why: changes.append((up, why)),
    )
    replacement = InProcessAgent(sim_speed=20.0)  # a fresh agent: counts and aseq from zero
    try:
        link.move(0.1)
        first_id = link.welcome["agent_id"]
        before = link.scan().odom
        proxy.target_port = replacement.port
        proxy.cut()
        # The callback runs on the link's thread just after it marks itself connected.
        assert wait_for(
            lambda: (
                link.connected
                and link.welcome["agent_id"] != first_id
                and bool(changes)
                and changes[-1] == (True, None)
            )
        )
        assert changes[0][0] is False
        assert replacement.hardware.encoder_counts() == (0, 0)
        after = link.scan().odom
        assert after == pytest.approx(before)  # no jump back to the new agent's zero counts
        link.move(0.05)
        assert link.scan().odom.x == pytest.approx(before.x + 0.05, abs=0.01)
    finally:
        link.close()
        replacement.close()


def test_stop_preempts_a_running_move_and_status_answers_during_a_scan(
    agent: InProcessAgent,
) -> None:
    link = EV3Link("127.0.0.1", agent.port, TOKEN)  # real time: a 1 m move takes 10 s
    try:
        mover = threading.Thread(target=link.move, args=(1.0,))
        mover.start()
        assert wait_for(lambda: agent.hardware.encoder_counts()[0] > 10)
        t_stop = time.monotonic()
        link.stop()
        mover.join(timeout=2.0)
        assert not mover.is_alive()
        assert agent.stops_after(t_stop)[0] - t_stop < STOP_BOUND_S
        assert link.interrupted_count == 1
        counts = agent.hardware.encoder_counts()
        assert 10 < counts[0] < 1000  # far short of the 1 m (2046 degrees)
        assert link.odometry_pose.x == pytest.approx(counts[0] * math.pi * 0.056 / 360, abs=0.003)

        scanner = threading.Thread(target=link.scan)
        scanner.start()
        time.sleep(0.3)
        t_ask = time.monotonic()
        assert link.status().battery_v is not None
        assert time.monotonic() - t_ask < 1.0  # not queued behind the 4.7 s scan
        assert scanner.is_alive()
        agent.hardware.sim_speed = 50.0
        scanner.join(timeout=5.0)
    finally:
        link.close()


# --- peers that are not well-behaved agents ----------------------------------------------------

FAKE_WELCOME = {
    "type": "welcome",
    "version": 1,
    "agent_id": "fake",
    "last_seq": 0,
    "robot": {
        "wheel_diameter_m": 0.056,
        "axle_track_m": 0.12,
        "sensor": "ir",
        "turret_angles_deg": [-90.0 + 5.0 * i for i in range(36)],
    },
}


def welcoming(script: Script, welcome: dict[str, Any] = FAKE_WELCOME) -> Script:
    """A fake agent's script: take the hello, answer ``welcome``, then run ``script``."""

    def run(conn: socket.socket) -> None:
        with conn:
            conn.settimeout(5.0)
            conn.recv(65536)  # the hello
            conn.sendall((json.dumps(welcome) + "\n").encode())
            script(conn)

    return run


def attempts_within(window_s: float, timing: ChannelTiming) -> int:
    """The most connections the backoff allows in ``window_s`` after a first one, when every
    connection drops at once: 1 + how many of the growing delays fit in the window."""
    count, elapsed_s, delay_s = 1, 0.0, timing.backoff_initial_s
    while elapsed_s + delay_s <= window_s:
        elapsed_s += delay_s
        count += 1
        delay_s = min(2.0 * delay_s, timing.backoff_max_s)
    return count


def test_a_peer_that_welcomes_and_hangs_up_is_called_ever_less_often() -> None:
    """A connection that drops at once does not reset the backoff (it did: ten calls a second)."""
    peer = FakeAgent(welcoming(lambda conn: None))  # welcome, then close
    timing = ChannelTiming()  # backoff from 0.05 s, doubling up to 2 s
    window_s = 3.0
    link = EV3Link("127.0.0.1", peer.port, TOKEN, timing=timing)
    try:
        time.sleep(window_s)
        first = peer.accept_times_s[0]
        within = [t for t in peer.accept_times_s if t - first <= window_s]
        # 6: at 0, .05, .15, .35, .75 and 1.55 s at the earliest (it was some 30)
        assert 2 <= len(within) <= attempts_within(window_s, timing)
    finally:
        link.close()
        peer.close()


def test_a_line_of_8_mib_without_a_newline_drops_the_link_with_the_reason() -> None:
    def flood(conn: socket.socket) -> None:
        chunk = b"x" * 65536
        for _ in range(8 * 16):
            conn.sendall(chunk)
        time.sleep(5)

    peer = FakeAgent(welcoming(flood))
    changes: list[tuple[bool, str | None]] = []
    link = EV3Link(
        "127.0.0.1",
        peer.port,
        TOKEN,
        on_connection_change=lambda up, why: changes.append((up, why)),
    )
    try:
        assert wait_for(lambda: bool(changes), timeout_s=10.0)
        connected, reason = changes[0]
        assert connected is False
        assert reason is not None and "a line longer than 1 MiB" in reason
        assert reason.endswith("the connection was dropped")
    finally:
        link.close()
        peer.close()


def test_a_welcome_without_the_robot_is_a_clean_link_error_and_not_retried() -> None:
    welcome = {k: v for k, v in FAKE_WELCOME.items() if k != "robot"}
    peer = FakeAgent(welcoming(lambda conn: time.sleep(5), welcome))
    try:
        with pytest.raises(IncompatibleAgentError, match="the EV3 agent's welcome lacks robot"):
            EV3Link("127.0.0.1", peer.port, TOKEN, timing=ChannelTiming(connect_timeout_s=2.0))
        assert len(peer.accept_times_s) == 1
    finally:
        peer.close()


def test_no_agent_is_an_unreachable_error_that_takes_the_whole_timeout() -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = int(sock.getsockname()[1])  # bound, not listening: refused at once
        t0 = time.monotonic()
        with pytest.raises(AgentUnreachableError, match=f"127.0.0.1:{port}: connect failed"):
            EV3Link("127.0.0.1", port, TOKEN, timing=ChannelTiming(connect_timeout_s=1.0))
        assert time.monotonic() - t0 >= 0.95  # not at once: refused looks like silent
