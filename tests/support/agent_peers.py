"""Test peers of the EV3 link: the real agent on a thread of the test process, and a bare
client that sends what the server's link never would. Shared by the link's integration
tests and the security tests (import as ``tests.support.agent_peers``)."""

from __future__ import annotations

import contextlib
import json
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
AGENT_DIR = ROOT / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_config  # noqa: E402
import agent_server  # noqa: E402
import hardware_sim  # noqa: E402


class InProcessAgent:
    """A real agent server object with simulated hardware, on a thread of this process;
    on ``port``, or on a free one (an agent that comes back after a crash takes the port
    of the one before)."""

    def __init__(self, token: str, world: str = "arena", *, port: int = 0, **settings: Any) -> None:
        overrides = {
            "token": token,
            "hardware": "sim",
            "world": str(ROOT / "sim_worlds" / f"{world}.yaml"),
            "host": "127.0.0.1",
            "port": 0,
            **settings,
        }
        self.config = agent_config.load_config(None, overrides)
        self.hardware = hardware_sim.SimHardware(self.config)
        self.agent = agent_server.Agent(self.hardware, self.config)
        self.port = self.agent.bind("127.0.0.1", port)
        self._thread = threading.Thread(target=self.agent.serve_forever, daemon=True)
        self._thread.start()

    def pose(self) -> tuple[list[float], tuple[int, int]]:
        """The simulator's true pose and the encoder counts: what 'did not move' means."""
        return self.hardware.truth(), self.hardware.encoder_counts()

    def stops_after(self, t_s: float) -> list[float]:
        return [t for t in self.hardware.stop_times_s if t >= t_s]

    def close(self) -> None:
        self.agent.shutdown()
        self._thread.join(timeout=5)
        self.hardware.close()


class RawClient:
    """A bare protocol client: it sends what the server's link never would."""

    def __init__(self, port: int, token: str, timeout_s: float = 5.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        self.token = token
        self.timeout_s = timeout_s
        self._buffer = b""

    def send(self, message: dict[str, Any] | bytes) -> None:
        data = message if isinstance(message, bytes) else (json.dumps(message) + "\n").encode()
        self.sock.sendall(data)

    def recv(self, timeout_s: float | None = None) -> dict[str, Any] | None:
        """The next message, or None when the agent closed the connection."""
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while b"\n" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("no message from the agent")
            self.sock.settimeout(remaining)
            try:
                data = self.sock.recv(65536)
            except ConnectionResetError:
                return None
            if not data:
                return None
            self._buffer += data
        line, self._buffer = self._buffer.split(b"\n", 1)
        message: dict[str, Any] = json.loads(line)
        return message

    def recv_until(
        self, accept: Callable[[dict[str, Any]], bool], timeout_s: float | None = None
    ) -> dict[str, Any]:
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while True:
            message = self.recv(max(deadline - time.monotonic(), 0.01))
            assert message is not None, "the agent closed the connection"
            if accept(message):
                return message

    def hello(self, token: str | None = None, client_id: str = "raw") -> dict[str, Any] | None:
        hello = {
            "type": "hello",
            "version": 1,
            "token": token or self.token,
            "client_id": client_id,
        }
        self.send(hello)
        return self.recv()

    def close(self) -> None:
        self.sock.close()


Script = Callable[[socket.socket], None]


class FakeAgent:
    """A listener of the test on a loopback address that runs ``script`` on every connection
    it accepts: an agent that answers as no real one would (or as a real one, by hand)."""

    def __init__(self, script: Script, host: str = "127.0.0.1", port: int = 0) -> None:
        self.script = script
        self.accept_times_s: list[float] = []
        self._listener = socket.create_server((host, port))
        self._listener.settimeout(0.1)
        self.host, self.port = host, int(self._listener.getsockname()[1])
        self._closed = False
        self._conns: list[socket.socket] = []
        self._thread = threading.Thread(target=self._accept_loop, daemon=True)
        self._thread.start()

    @property
    def accepted(self) -> int:
        return len(self.accept_times_s)

    def _accept_loop(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.accept_times_s.append(time.monotonic())
            self._conns.append(conn)
            threading.Thread(target=self._run, args=(conn,), daemon=True).start()

    def _run(self, conn: socket.socket) -> None:
        with contextlib.suppress(OSError):
            self.script(conn)

    def close(self) -> None:
        self._closed = True
        self._listener.close()
        self._thread.join(timeout=2)
        for conn in self._conns:
            with contextlib.suppress(OSError):
                conn.close()


@contextlib.contextmanager
def fake_agent(script: Script, host: str = "127.0.0.1", port: int = 0) -> Iterator[FakeAgent]:
    agent = FakeAgent(script, host, port)
    try:
        yield agent
    finally:
        agent.close()
