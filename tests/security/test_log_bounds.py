"""Uploaded logs cannot cost gigabytes: a gzip bomb without line breaks, scans that outrun
their odometry, positions out of this world; each answered in words, the server serving on."""

from __future__ import annotations

import gzip
import io
import json
import tracemalloc
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.ev3.sensors import ir_geometry
from backend.logs.base import LogFormatError, LogHeader
from backend.logs.jsonl import header_line, step_line
from backend.logs.open_log import open_log
from backend.logs.text_lines import MAX_LINE_CHARS
from backend.service.app import create_app
from backend.slam.observation import Observation
from backend.slam.pose import Pose

SERVER = "http://127.0.0.1"
BOMB_INFLATED_BYTES = 64 * 1024 * 1024


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(tmp_path / "data", tmp_path / "none"), base_url=SERVER) as c:
        yield c


def gzip_bomb(inflated_bytes: int = BOMB_INFLATED_BYTES) -> bytes:
    """A gzip file of a few tens of KB that inflates to ``inflated_bytes`` of one line."""
    out = io.BytesIO()
    with gzip.GzipFile(fileobj=out, mode="wb", compresslevel=9) as stream:
        chunk = b"FLASER " + b"1" * (1024 * 1024 - 7)
        for _ in range(inflated_bytes // len(chunk)):
            stream.write(chunk)
            chunk = b"1" * (1024 * 1024)
    return out.getvalue()


def peak_mb(action: object) -> float:
    tracemalloc.start()
    try:
        action()  # type: ignore[operator]
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def test_a_gzip_bomb_without_line_breaks_is_refused_holding_one_line(tmp_path: Path) -> None:
    path = tmp_path / "bomb.log.gz"
    path.write_bytes(gzip_bomb())
    assert path.stat().st_size < 1024 * 1024  # the whole attack is small

    def open_it() -> None:
        with pytest.raises(LogFormatError, match="without a line break"):
            open_log(path)

    # The old reader held the 64 MB line (and its str copy); now at most one capped line.
    assert peak_mb(open_it) < 8 * MAX_LINE_CHARS / 2**20


def test_the_upload_of_a_gzip_bomb_answers_422_in_words(client: TestClient) -> None:
    reply = client.post(
        "/api/logs", files={"log": ("bomb.log.gz", gzip_bomb(), "application/gzip")}
    )
    assert reply.status_code == 422 and "without a line break" in reply.json()["detail"]
    assert client.get("/api/health").status_code == 200


def test_scans_that_outrun_the_odometry_are_not_held_all_at_once(tmp_path: Path) -> None:
    """One ODOM line, then 20,000 FLASER lines stamped after it: read as they come."""
    beams = " ".join(["2.5"] * 180)
    lines = ["ODOM 0 0 0 0 0 0 0.0 host 0.0"]
    lines += [
        f"FLASER 180 {beams} 0 0 0 0 0 0 {0.1 * (i + 1):.1f} host {0.1 * (i + 1):.1f}"
        for i in range(20_000)
    ]
    path = tmp_path / "outrun.log"
    path.write_text("\n".join(lines) + "\n")
    counted = 0

    def read_all() -> None:
        nonlocal counted
        counted = sum(1 for _ in open_log(path).steps)

    # 20,000 held scans of 180 beams would be 29 MB of ranges alone.
    assert peak_mb(read_all) < 8.0
    assert counted == 20_000


@pytest.mark.parametrize("odom", [[1e308, 0.0, 0.0], [0.0, -2e5, 0.0]])
def test_odometry_out_of_this_world_is_refused_at_upload(
    client: TestClient, odom: list[float]
) -> None:
    header = header_line(LogHeader(sensor=ir_geometry()))
    good = step_line(Observation(t=0.0, odom=Pose(0.0, 0.0, 0.0), ranges_m=np.full(36, 0.5)))
    far = json.loads(good)
    far["odom"] = odom
    body = "\n".join([header, good, json.dumps(far)]).encode() + b"\n"
    reply = client.post("/api/logs", files={"log": ("far.jsonl", body, "application/octet-stream")})
    assert reply.status_code == 422, reply.text
    assert "km from the origin" in reply.json()["detail"]


def test_a_corrupt_gzip_stream_is_refused(tmp_path: Path) -> None:
    data = bytearray(gzip.compress(b"ODOM 0 0 0 0 0 0 0.0 host 0.0\n" * 1000))
    data[40:60] = b"\xff" * 20
    path = tmp_path / "corrupt.log.gz"
    path.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match="decompress"):
        list(open_log(path).steps)
