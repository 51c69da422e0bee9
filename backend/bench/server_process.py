"""The service as a real subprocess on 127.0.0.1, for the benchmarks that measure it from outside.

A subprocess, so that its CPU time and memory are its own and a client in the
benchmark's process does not share its interpreter lock.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from pathlib import Path
from typing import Any

START_LIMIT_S = 30.0  # the server must answer /api/health within this


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def request(url: str, body: dict[str, Any] | None = None, timeout_s: float = 30.0) -> Any:
    """GET (no body) or POST a JSON body; the JSON answer."""
    data = json.dumps(body).encode() if body is not None else None
    message = urllib.request.Request(
        url,
        data=data,
        headers={"Content-Type": "application/json"},
        method="POST" if data else "GET",
    )
    with urllib.request.urlopen(message, timeout=timeout_s) as reply:
        return json.load(reply)


def upload_world(base: str, image: bytes, name: str, resolution_m: float) -> str:
    """POST a world image (multipart, as the dashboard sends it); its new id."""
    boundary = uuid.uuid4().hex
    parts = [
        ('name="name"', name.encode()),
        ('name="resolution"', str(resolution_m).encode()),
        (f'name="image"; filename="{name}.png"\r\nContent-Type: image/png', image),
    ]
    body = b"".join(
        f"--{boundary}\r\nContent-Disposition: form-data; {header}\r\n\r\n".encode()
        + content
        + b"\r\n"
        for header, content in parts
    )
    body += f"--{boundary}--\r\n".encode()
    message = urllib.request.Request(
        f"{base}/api/worlds",
        data=body,
        headers={"Content-Type": f"multipart/form-data; boundary={boundary}"},
        method="POST",
    )
    with urllib.request.urlopen(message, timeout=60) as reply:
        return str(json.load(reply)["id"])


class Server:
    """``python -m backend serve`` on a free port of 127.0.0.1 with its data in ``folder``."""

    def __init__(self, folder: Path, options: list[str] | None = None) -> None:
        """``options``: more of ``serve``'s command-line options."""
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "backend",
                "serve",
                "--port",
                str(self.port),
                "--data-dir",
                str(folder),
                "--no-auth",  # a loopback bind that only the benchmark's own client uses
                *(options or []),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + START_LIMIT_S
        while True:
            try:
                request(f"{self.base}/api/health")
                return
            except OSError:
                if time.monotonic() > deadline or self.process.poll() is not None:
                    self.process.kill()
                    raise RuntimeError("the server did not start") from None
                time.sleep(0.1)

    @property
    def pid(self) -> int:
        return self.process.pid

    def stop(self, limit_s: float) -> float:
        """A graceful stop (SIGTERM: every session pauses and writes its final snapshot),
        cut short after ``limit_s``; the seconds it took."""
        stopping = time.monotonic()
        self.process.terminate()
        try:
            self.process.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        return time.monotonic() - stopping
