"""Small uploads cannot cost the server gigabytes: measured as the peak resident memory
(VmHWM) of a real server process, before and after each attack."""

from __future__ import annotations

import gzip
import io
import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from PIL import Image, ImageDraw

PEAK_GROWTH_LIMIT_MB = 100  # the review measured 950 MB for the image, 1,900 for the log


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, int]]:
    port = free_port()
    command = [sys.executable, "-m", "backend", "serve", "--port", str(port), "--no-auth"]
    process = subprocess.Popen(
        [*command, "--data-dir", str(tmp_path / "data")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            urllib.request.urlopen(f"{base}/api/health", timeout=1).close()
            break
        except OSError:
            assert process.poll() is None and time.monotonic() < deadline, "no server"
            time.sleep(0.1)
    try:
        yield base, process.pid
    finally:
        process.terminate()
        process.wait(timeout=10)


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM in /proc")


def post_file(url: str, field: str, name: str, data: bytes) -> tuple[int, str]:
    boundary = uuid.uuid4().hex
    body = (
        (
            f'--{boundary}\r\nContent-Disposition: form-data; name="{field}"; filename="{name}"\r\n'
            "Content-Type: application/octet-stream\r\n\r\n"
        ).encode()
        + data
        + f"\r\n--{boundary}--\r\n".encode()
    )
    request = urllib.request.Request(
        url, data=body, headers={"Content-Type": f"multipart/form-data; boundary={boundary}"}
    )
    try:
        with urllib.request.urlopen(request, timeout=120) as reply:
            return reply.status, reply.read().decode()
    except urllib.error.HTTPError as error:
        return error.code, json.load(error)["detail"]


def big_maze_png() -> bytes:
    """4096 x 4096 pixels, 1 bit, a few KB: walls around the edge and a comb of walls."""
    image = Image.new("1", (4096, 4096), 1)
    draw = ImageDraw.Draw(image)
    draw.rectangle([0, 0, 4095, 4095], outline=0, width=3)
    for x in range(200, 4000, 400):
        draw.line([x, 0, x, 3000], fill=0, width=3)
    buffer = io.BytesIO()
    image.save(buffer, "PNG", optimize=True)
    return buffer.getvalue()


def test_a_small_huge_image_costs_little_memory(server: tuple[str, int]) -> None:
    base, pid = server
    image = big_maze_png()
    assert len(image) < 16 * 1024
    before = peak_rss_mb(pid)
    status, _ = post_file(f"{base}/api/worlds", "image", "maze.png", image)
    assert status == 201
    assert peak_rss_mb(pid) - before < PEAK_GROWTH_LIMIT_MB


def test_a_gzip_bomb_costs_little_memory(server: tuple[str, int]) -> None:
    base, pid = server
    buffer = io.BytesIO()
    with gzip.GzipFile(fileobj=buffer, mode="wb", compresslevel=9) as stream:
        for _ in range(256):  # 256 MB of one line
            stream.write(b"1" * (1024 * 1024))
    before = peak_rss_mb(pid)
    status, detail = post_file(f"{base}/api/logs", "log", "bomb.log.gz", buffer.getvalue())
    assert status == 422 and "line break" in detail
    assert peak_rss_mb(pid) - before < PEAK_GROWTH_LIMIT_MB
