"""The agent protocol module: framing, parsing, validation; and the settings."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

AGENT_DIR = Path(__file__).resolve().parents[3] / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_config  # noqa: E402
import agent_protocol  # noqa: E402
from agent_protocol import ProtocolError, parse_message  # noqa: E402


def line(message: dict) -> bytes:
    return json.dumps(message).encode()


def test_encode_is_one_compact_line_and_refuses_nan() -> None:
    data = agent_protocol.encode({"type": "pong", "t": 1.5})
    assert data == b'{"t":1.5,"type":"pong"}\n'
    with pytest.raises(ValueError):
        agent_protocol.encode({"type": "odom", "t": float("nan")})


@pytest.mark.parametrize(
    "message",
    [
        {"type": "hello", "version": 1, "token": "x"},
        {"type": "hello", "version": 1, "token": "x", "client_id": "c", "resume_from": 12},
        {"type": "ping"},
        {"type": "drive", "seq": 1, "left_deg_per_s": 100, "right_deg_per_s": -100.5},
        {"type": "move", "seq": 2, "distance_m": -0.1},
        {"type": "move", "seq": 3, "distance_m": 0.1, "speed_m_per_s": 0.05},
        {"type": "rotate", "seq": 4, "angle_deg": 90},
        {"type": "scan", "seq": 5},
        {"type": "stop", "seq": 6},
        {"type": "status", "seq": 7, "future_field": "ignored"},
    ],
)
def test_valid_messages_parse(message: dict) -> None:
    assert parse_message(line(message)) == message


@pytest.mark.parametrize(
    ("data", "code", "seq"),
    [
        (b"", "bad_json", None),
        (b"   ", "bad_json", None),
        (b"{nope", "bad_json", None),
        (b"\xff\xfe", "bad_json", None),
        (b"42", "bad_message", None),
        (b'{"seq": 1}', "bad_message", None),
        (b'{"type": 7}', "bad_message", None),
        (b'{"type": "jump", "seq": 9}', "unknown_type", 9),
        (b'{"type": "scan"}', "bad_message", None),
        (b'{"type": "scan", "seq": 0}', "bad_message", None),
        (b'{"type": "scan", "seq": "1"}', "bad_message", None),
        (b'{"type": "scan", "seq": true}', "bad_message", None),
        (b'{"type": "move", "seq": 3}', "bad_message", 3),
        (b'{"type": "move", "seq": 3, "distance_m": true}', "bad_message", 3),
        (b'{"type": "move", "seq": 3, "distance_m": NaN}', "bad_message", 3),
        (b'{"type": "move", "seq": 3, "distance_m": 1, "speed_m_per_s": 0}', "bad_message", 3),
        (b'{"type": "drive", "seq": 4, "left_deg_per_s": 1}', "bad_message", 4),
        (b'{"type": "hello", "version": "1", "token": "x"}', "bad_message", None),
        (b'{"type": "hello", "version": 1}', "bad_message", None),
        (b'{"type": "hello", "version": 1, "token": 5}', "bad_message", None),
    ],
)
def test_malformed_messages_raise_a_protocol_error_with_a_code(
    data: bytes, code: str, seq: int | None
) -> None:
    with pytest.raises(ProtocolError) as raised:
        parse_message(data)
    assert raised.value.code == code
    assert raised.value.seq == seq
    reply = raised.value.to_message()
    assert reply["type"] == "error" and reply["code"] == code and reply["message"]
    assert ("seq" in reply) == (seq is not None)


def test_line_buffer_splits_lines_across_chunks() -> None:
    buffer = agent_protocol.LineBuffer()
    assert buffer.feed(b'{"type": "pi') == []
    assert buffer.feed(b'ng"}\n{"type"') == [b'{"type": "ping"}']
    assert buffer.feed(b': "ping"}\n\n') == [b'{"type": "ping"}', b""]


def test_an_overlong_line_is_reported_once_and_skipped() -> None:
    buffer = agent_protocol.LineBuffer(max_line_bytes=10)
    items = buffer.feed(b"x" * 25)
    assert len(items) == 1 and items[0].code == "line_too_long"
    assert buffer.feed(b"y" * 30) == []  # the same line goes on: nothing new to report
    assert buffer.feed(b"zz\nok\n") == [b"ok"]
    items = buffer.feed(b"0123456789AB\nfine\n")
    assert isinstance(items[0], ProtocolError) and items[1] == b"fine"


def test_config_merges_defaults_file_and_flags(tmp_path: Path) -> None:
    path = tmp_path / "robot.json"
    path.write_text(json.dumps({"wheel_diameter_m": 0.0432, "sensor": "ultrasonic", "token": "a"}))
    config = agent_config.load_config(str(path), {"token": "b", "axle_track_m": None})
    assert config["wheel_diameter_m"] == 0.0432
    assert config["sensor"] == "ultrasonic"
    assert config["token"] == "b"  # flags win
    assert config["axle_track_m"] == agent_config.DEFAULTS["axle_track_m"]  # None: not given
    description = agent_config.robot_description(config)
    assert description["turret_angles_deg"] == [10.0 * i for i in range(36)]


@pytest.mark.parametrize(
    ("settings", "problem"),
    [
        ({}, "token"),
        ({"token": "t", "wheel_diameter_m": 0}, "wheel_diameter_m"),
        ({"token": "t", "sensor": "lidar"}, "sensor"),
        ({"token": "t", "left_port": "outE"}, "left_port"),
        ({"token": "t", "hardware": "sim"}, "--world"),
        ({"token": "t", "turret_direction": 2}, "turret_direction"),
        ({"token": "change-me"}, "placeholder"),
    ],
)
def test_bad_settings_are_refused_by_name(settings: dict, problem: str) -> None:
    with pytest.raises(agent_config.ConfigError, match=problem):
        agent_config.load_config(None, settings)


def test_unknown_settings_in_the_file_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "robot.json"
    path.write_text('{"token": "t", "wheel_diamter_m": 0.05}')
    with pytest.raises(agent_config.ConfigError, match="wheel_diamter_m"):
        agent_config.load_config(str(path))


def test_the_example_config_loads() -> None:
    config = agent_config.load_config(str(AGENT_DIR / "config.example.json"), {"token": "t"})
    assert config["left_port"] == "outA" and config["turret_port"] == "outC"


def test_the_command_line_refuses_bad_settings_with_a_message() -> None:
    import subprocess

    result = subprocess.run(
        [sys.executable, str(AGENT_DIR / "ev3_agent.py"), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": "/usr/bin:/bin"},
    )
    assert result.returncode == 2
    assert "token is required" in result.stderr
