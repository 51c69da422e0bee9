"""`python -m backend serve` end to end: a real process, a real socket on 127.0.0.1."""

import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_serve_answers_health_on_loopback_and_applies_its_limits(tmp_path: Path) -> None:
    port = free_port()
    data_dir = tmp_path / "data"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "backend",
            "serve",
            "--port",
            str(port),
            "--data-dir",
            str(data_dir),
            "--max-particles",
            "10",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 30
        body = None
        while time.monotonic() < deadline and body is None:
            try:
                with urllib.request.urlopen(
                    f"http://127.0.0.1:{port}/api/health", timeout=1
                ) as reply:
                    body = json.load(reply)
            except OSError:
                assert process.poll() is None, (
                    process.stdout.read().decode() if process.stdout else ""
                )
                time.sleep(0.1)
        assert body is not None and body["status"] == "ok"
        # Signed in by default: a token made on first start, private to the server's user.
        token_file = data_dir / "token"
        assert token_file.stat().st_mode & 0o777 == 0o600
        token = token_file.read_text().strip()
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/worlds", timeout=10)
        assert refused.value.code == 401 and "sign in" in json.load(refused.value)["detail"]
        request = urllib.request.Request(
            f"http://127.0.0.1:{port}/api/sessions",
            data=json.dumps({"world_id": "arena", "particles": 50}).encode(),
            headers={"Content-Type": "application/json", "Authorization": f"Bearer {token}"},
        )
        try:
            urllib.request.urlopen(request, timeout=10)
        except urllib.error.HTTPError as error:
            assert error.code == 422
            assert "10" in json.load(error)["detail"]
        else:
            raise AssertionError("a session over --max-particles was accepted")
    finally:
        process.terminate()
        process.wait(timeout=10)
    printed = process.stdout.read().decode() if process.stdout else ""
    assert f"http://127.0.0.1:{port}/?token={token}" in printed


def test_help_lists_the_subcommands() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "backend", "--help"], capture_output=True, text=True, check=True
    )
    for command in ("serve", "record", "bench"):
        assert command in result.stdout
