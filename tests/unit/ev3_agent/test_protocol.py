"""The agent protocol module: framing, parsing, validation; and the settings."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

AGENT_DIR = Path(__file__).resolve().parents[3] / "ev3_agent"
if str(AGENT_DIR) not in sys.path:
    sys.path.insert(0, str(AGENT_DIR))
import agent_config  # noqa: E402
import agent_protocol  # noqa: E402
from agent_protocol import ProtocolError, parse_message  # noqa: E402

TOKEN = "unit-test-token"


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
        (b'{"type": "move", "seq": 3, "distance_m": "far"}', "bad_message", 3),
        (b'{"type": "move", "seq": 3, "distance_m": 1, "speed_m_per_s": 0}', "bad_message", 3),
        (b'{"type": "drive", "seq": 4, "left_deg_per_s": 1}', "bad_message", 4),
        (b'{"type": "scan", "seq": 1' + b"0" * 5000 + b"}", "bad_json", None),  # no int of it
        (b'{"type": "hello", "version": 1' + b"0" * 60000 + b', "token": "x"}', "bad_json", None),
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
    settings = {"wheel_diameter_m": 0.0432, "sensor": "ultrasonic", "token": "file-token-123"}
    path.write_text(json.dumps(settings))
    config = agent_config.load_config(str(path), {"token": "flag-token-456", "axle_track_m": None})
    assert config["wheel_diameter_m"] == 0.0432
    assert config["sensor"] == "ultrasonic"
    assert config["token"] == "flag-token-456"  # flags win
    assert config["axle_track_m"] == agent_config.DEFAULTS["axle_track_m"]  # None: not given
    description = agent_config.robot_description(config)
    assert description["turret_angles_deg"] == [10.0 * i for i in range(36)]


@pytest.mark.parametrize(
    ("settings", "problem"),
    [
        ({"token": TOKEN, "wheel_diameter_m": 0}, "wheel_diameter_m"),
        ({"token": TOKEN, "sensor": "lidar"}, "sensor"),
        ({"token": TOKEN, "left_port": "outE"}, "left_port"),
        ({"token": TOKEN, "hardware": "sim"}, "--world"),
        ({"token": TOKEN, "turret_direction": 2}, "turret_direction"),
        ({"token": TOKEN, "max_wheel_speed_deg_per_s": 2000}, "1050, the large motor"),
        ({"token": TOKEN, "turret_speed_deg_per_s": 5000}, "1560, the medium motor"),
        ({"token": TOKEN, "move_speed_m_per_s": 3.0}, "move_speed_m_per_s must be at most 1"),
        ({"token": "change-me"}, "placeholder"),
        ({"token": "a"}, "at least 12 characters, this one has 1"),
        ({"token": "elevenchars"}, "at least 12 characters, this one has 11"),
        ({"token": ""}, "at least 12 characters, this one has 0"),
        ({"token": 123456789012345}, "must be a string"),
    ],
)
def test_bad_settings_are_refused_by_name(settings: dict, problem: str) -> None:
    with pytest.raises(agent_config.ConfigError, match=problem):
        agent_config.load_config(None, settings)


def test_unknown_settings_in_the_file_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "robot.json"
    path.write_text('{"token": "unknown-setting-test", "wheel_diamter_m": 0.05}')
    with pytest.raises(agent_config.ConfigError, match="wheel_diamter_m"):
        agent_config.load_config(str(path))


def test_the_example_config_loads() -> None:
    config = agent_config.load_config(str(AGENT_DIR / "config.example.json"), {"token": TOKEN})
    assert config["left_port"] == "outA" and config["turret_port"] == "outC"


def test_the_command_line_refuses_a_short_token_and_says_how_to_make_one() -> None:
    import subprocess

    result = subprocess.run(
        [sys.executable, str(AGENT_DIR / "ev3_agent.py"), "--port", "0", "--token", "a"],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": "/usr/bin:/bin"},
    )
    assert result.returncode == 2
    assert "at least 12 characters" in result.stderr
    assert agent_config.MAKE_A_TOKEN in result.stderr
    assert "LISTENING" not in result.stdout


def test_no_token_is_allowed_and_a_made_token_passes_the_rules() -> None:
    """Without a token the entry point makes one (tests/security runs that end to end)."""
    assert agent_config.load_config(None, {})["token"] is None
    made = {agent_config.new_token() for _ in range(20)}
    assert len(made) == 20  # random
    for token in made:
        agent_config.check_token(token)
        assert len(token) == 24 and re.fullmatch(r"[A-Za-z0-9_-]+", token)


# --- the limits on commands ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("message", "bound"),
    [
        ({"type": "move", "distance_m": 1e308}, "|distance_m| <= 5 m"),
        ({"type": "move", "distance_m": float("nan")}, "|distance_m| <= 5 m"),
        ({"type": "move", "distance_m": float("-inf")}, "|distance_m| <= 5 m"),
        ({"type": "move", "distance_m": -5.001}, "|distance_m| <= 5 m"),
        ({"type": "move", "distance_m": 10**400}, "|distance_m| <= 5 m"),
        ({"type": "move", "distance_m": 1, "speed_m_per_s": 2.0}, "0 < speed_m_per_s <= 1 m/s"),
        ({"type": "rotate", "angle_deg": -1e300}, "|angle_deg| <= 1080 deg"),
        ({"type": "rotate", "angle_deg": 1081}, "|angle_deg| <= 1080 deg"),
        ({"type": "rotate", "angle_deg": 90, "speed_deg_per_s": 1e9}, "speed_deg_per_s <= 1080"),
        ({"type": "drive", "left_deg_per_s": 0, "right_deg_per_s": 901}, "<= 900 deg/s"),
        ({"type": "drive", "left_deg_per_s": float("nan"), "right_deg_per_s": 0}, "<= 900 deg/s"),
    ],
)
def test_numbers_beyond_their_bound_are_named_with_the_bound(message: dict, bound: str) -> None:
    problem = agent_protocol.bound_problem(message, max_wheel_speed_deg_per_s=900.0)
    assert problem is not None and bound in problem
    assert message["type"] in problem and len(problem) < 200  # a 400-digit number is cut short


@pytest.mark.parametrize(
    "message",
    [
        {"type": "move", "distance_m": 5.0},
        {"type": "move", "distance_m": -0.2, "speed_m_per_s": 0.3},
        {"type": "rotate", "angle_deg": -1080},
        {"type": "drive", "left_deg_per_s": -900, "right_deg_per_s": 900},
        {"type": "scan"},
        {"type": "status"},
    ],
)
def test_numbers_within_their_bound_pass(message: dict) -> None:
    assert agent_protocol.bound_problem(message, max_wheel_speed_deg_per_s=900.0) is None


def test_a_drive_is_bounded_by_the_motor_even_if_the_setting_is_higher() -> None:
    message = {"type": "drive", "left_deg_per_s": 1051, "right_deg_per_s": 0}
    problem = agent_protocol.bound_problem(message, max_wheel_speed_deg_per_s=5000.0)
    assert problem is not None and "<= 1050 deg/s" in problem


def test_non_numbers_are_bad_messages_that_name_the_bound() -> None:
    with pytest.raises(ProtocolError) as raised:
        parse_message(b'{"type": "move", "seq": 3, "distance_m": "1e308"}')
    assert raised.value.code == "bad_message" and "|distance_m| <= 5 m" in raised.value.message
    # NaN and infinity parse (Python's json reads them), for bound_problem to refuse by name.
    message = parse_message(b'{"type": "rotate", "seq": 4, "angle_deg": NaN}')
    assert "|angle_deg| <= 1080 deg" in agent_protocol.bound_problem(message)


# --- the seq window --------------------------------------------------------------------------


def test_a_seq_within_the_window_or_at_or_below_the_last_is_fine() -> None:
    window = agent_protocol.SEQ_WINDOW
    assert agent_protocol.seq_problem(6, 5) is None
    assert agent_protocol.seq_problem(5 + window, 5) is None
    assert agent_protocol.seq_problem(3, 5) is None  # a duplicate: answered as one, not refused
    assert agent_protocol.seq_problem(123456, 0) is None  # the first: a controller counting on


def test_a_wild_seq_is_refused_naming_the_window() -> None:
    window = agent_protocol.SEQ_WINDOW
    problem = agent_protocol.seq_problem(10**18, 5)
    assert problem is not None and "window" in problem and str(5 + window) in problem
    problem = agent_protocol.seq_problem(6 + window, 5)
    assert problem is not None and "window" in problem
    problem = agent_protocol.seq_problem(10**18, 0)  # even as the first: above 2**53 - 1
    assert problem is not None and str(agent_protocol.MAX_SEQ) in problem
