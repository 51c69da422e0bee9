"""The agent protocol: newline-delimited JSON, version 1 (docs/ev3_protocol.md).

Framing, parsing and validation live here, apart from the socket code, so that
every malformed line gets a clear error reply instead of killing the agent.
Python 3.5 and the standard library only: this file runs on the brick.
"""

import json
import math

PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 65536
"""A longer line is answered with line_too_long and skipped up to its newline."""

# --- limits ------------------------------------------------------------------------------
# Every number a command carries is bounded here, so no command can ask the motors for
# something absurd (1e308 metres, NaN degrees) or wedge the agent (a seq of 10**18).
# The server's moves are at most 0.2 m and its turns at most half a turn; the bounds
# leave room for the calibration in README.md (a 1 m move, three turns).

MAX_MOVE_DISTANCE_M = 5.0
"""|move.distance_m|: the far side of a large room; 50 s at the default 0.1 m/s."""
MAX_TURN_ANGLE_DEG = 1080.0
"""|rotate.angle_deg|: three full turns, the axle-track calibration in one command."""
MAX_MOVE_SPEED_M_PER_S = 1.0
"""move.speed_m_per_s: faster than any EV3 wheel goes (1050 deg/s on an 82 mm tyre: 0.75 m/s)."""
MAX_TURN_SPEED_DEG_PER_S = 1080.0
"""rotate.speed_deg_per_s of the robot; the wheel-speed limit below is usually tighter."""
MOTOR_MAX_SPEED_DEG_PER_S = 1050.0
"""The EV3 large motor's top speed (ev3dev's max_speed); drive speeds and the setting
max_wheel_speed_deg_per_s may not exceed it."""
MAX_COMMAND_DURATION_S = 60.0
"""The longest a move or turn may take at its speed: the server gives up on a reply after
60 s (ChannelTiming.command_timeout_s), so a longer one could only end as a timeout."""
SEQ_WINDOW = 65536
"""A new command's seq may be at most this far above the last one seen: the controller
counts up by one, and skips only commands it never sent (a request that timed out while
the line was down). Beyond it the seq is refused, so one wild seq cannot make every later
command look like a duplicate."""
MAX_SEQ = 2 ** 53 - 1
"""The largest integer a JSON number carries exactly (a double); above it, refused."""
MAX_INT_DIGITS = 20
"""A longer integer literal is not JSON the agent reads: no field needs one, and turning
thousands of digits into an int takes seconds on the brick (quadratic in Python 3.5)."""

_BOUNDS = {
    # field -> (largest magnitude, unit)
    "distance_m": (MAX_MOVE_DISTANCE_M, "m"),
    "angle_deg": (MAX_TURN_ANGLE_DEG, "deg"),
    "speed_m_per_s": (MAX_MOVE_SPEED_M_PER_S, "m/s"),
    "speed_deg_per_s": (MAX_TURN_SPEED_DEG_PER_S, "deg/s"),
    "left_deg_per_s": (MOTOR_MAX_SPEED_DEG_PER_S, "deg/s"),
    "right_deg_per_s": (MOTOR_MAX_SPEED_DEG_PER_S, "deg/s"),
}

COMMAND_TYPES = ("drive", "move", "rotate", "scan", "stop", "status")
"""Messages that carry a client ``seq`` and end with exactly one terminal reply."""
CONTROL_TYPES = ("hello", "ping")


class ProtocolError(Exception):
    """A line the agent (or the server) cannot act on; ``code`` is the machine-readable reason."""

    def __init__(self, code, message, seq=None):
        Exception.__init__(self, message)
        self.code = code
        self.message = message
        self.seq = seq

    def to_message(self):
        reply = {"type": "error", "code": self.code, "message": self.message}
        if self.seq is not None:
            reply["seq"] = self.seq
        return reply


def encode(message):
    """One message as one UTF-8 line; NaN and infinity are refused (they are not JSON)."""
    text = json.dumps(message, separators=(",", ":"), sort_keys=True, allow_nan=False)
    return (text + "\n").encode("utf-8")


class LineBuffer(object):
    """Splits a byte stream into lines; an overlong line becomes a ProtocolError item."""

    def __init__(self, max_line_bytes=MAX_LINE_BYTES):
        self.max_line_bytes = max_line_bytes
        self._pending = b""
        self._discarding = False

    def feed(self, data):
        """Return the complete lines (bytes, without newline) and errors found in ``data``."""
        items = []
        self._pending += data
        while True:
            end = self._pending.find(b"\n")
            if end < 0:
                break
            line = self._pending[:end]
            self._pending = self._pending[end + 1 :]
            if self._discarding:
                self._discarding = False  # the tail of an overlong line, already reported
                continue
            if len(line) > self.max_line_bytes:
                items.append(_too_long(self.max_line_bytes))
                continue
            items.append(line)
        if len(self._pending) > self.max_line_bytes:
            if not self._discarding:
                items.append(_too_long(self.max_line_bytes))
            self._discarding = True
            self._pending = b""
        return items


def _too_long(limit):
    return ProtocolError("line_too_long", "line longer than %d bytes, skipped" % limit)


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value):
    """A JSON number (NaN and infinity included: bound_problem refuses them by name)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# field name -> (check, required, description for the error message)
_INT = (_is_int, "an integer")
_NUMBER = (_is_number, "a number")
_STRING = (lambda v: isinstance(v, str), "a string")

_FIELDS = {
    "hello": {
        "version": (_INT, True),
        "token": (_STRING, True),
        "client_id": (_STRING, False),
        "resume_from": (_INT, False),
    },
    "ping": {},
    "drive": {"left_deg_per_s": (_NUMBER, True), "right_deg_per_s": (_NUMBER, True)},
    "move": {"distance_m": (_NUMBER, True), "speed_m_per_s": (_NUMBER, False)},
    "rotate": {"angle_deg": (_NUMBER, True), "speed_deg_per_s": (_NUMBER, False)},
    "scan": {},
    "stop": {},
    "status": {},
}
_POSITIVE = ("speed_m_per_s", "speed_deg_per_s")


def decode_json_line(line):
    """Bytes of one line -> a dict with a string ``type``; ProtocolError otherwise."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        raise ProtocolError("bad_json", "the line is not UTF-8")
    text = text.strip()
    if not text:
        raise ProtocolError("bad_json", "empty line")
    try:
        # str, not bytes: Python 3.5 cannot load bytes
        message = json.loads(text, parse_int=_parse_int)
    except ValueError as error:
        raise ProtocolError("bad_json", "not JSON: %s" % error)
    if not isinstance(message, dict):
        raise ProtocolError("bad_message", "a message must be a JSON object")
    if not isinstance(message.get("type"), str):
        raise ProtocolError("bad_message", "a message needs a string field 'type'")
    return message


def _parse_int(literal):
    digits = len(literal.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise ValueError("an integer of %d digits, more than %d" % (digits, MAX_INT_DIGITS))
    return int(literal)


def parse_message(line):
    """Decode and validate one line from the controller; unknown extra fields are ignored."""
    message = decode_json_line(line)
    kind = message["type"]
    seq = message.get("seq") if _is_int(message.get("seq")) else None
    if kind not in _FIELDS:
        known = ", ".join(sorted(_FIELDS))
        raise ProtocolError(
            "unknown_type", "unknown message type %r; known: %s" % (kind, known), seq
        )
    if kind in COMMAND_TYPES:
        if seq is None or seq < 1:
            raise ProtocolError("bad_message", "%s needs a positive integer 'seq'" % kind)
    for name, spec in _FIELDS[kind].items():
        (check, description), required = spec
        if name not in message:
            if required:
                raise ProtocolError(
                    "bad_message", "%s needs the field %r (%s)" % (kind, name, description), seq
                )
            continue
        value = message[name]
        if not check(value):
            if name in _BOUNDS:
                description = "%s (%s)" % (description, _bound_text(name))
            raise ProtocolError(
                "bad_message", "%s.%s must be %s" % (kind, name, description), seq
            )
        if name in _POSITIVE and _is_finite(value) and not value > 0:
            raise ProtocolError("bad_message", "%s.%s must be positive" % (kind, name), seq)
    return message


def _is_finite(value):
    """math.isfinite, also for an integer too large for a float (JSON allows any length)."""
    return _is_int(value) or math.isfinite(value)


def _show(value):
    """A value for an error message, cut short if it is an integer of a thousand digits."""
    text = repr(value)
    return text if len(text) <= 24 else text[:20] + "..."


def _bound_text(name, limit=None):
    largest, unit = _BOUNDS[name]
    if limit is not None:
        largest = min(largest, limit)
    if name in _POSITIVE:
        return "0 < %s <= %g %s" % (name, largest, unit)
    return "|%s| <= %g %s" % (name, largest, unit)


def bound_problem(message, max_wheel_speed_deg_per_s=MOTOR_MAX_SPEED_DEG_PER_S):
    """Why a parsed command's numbers are out of bounds (a sentence naming the bound), or None.

    Every number must be finite and within its bound above; a drive's wheel speeds also
    within ``max_wheel_speed_deg_per_s`` (the robot's setting). What a move or a turn
    needs of the wheels, and how long it takes, depends on the robot: agent_server checks it.
    """
    kind = message["type"]
    for name in sorted(_FIELDS.get(kind, {})):
        if name not in _BOUNDS or name not in message:
            continue
        value = message[name]
        limit = max_wheel_speed_deg_per_s if kind == "drive" else None
        largest = _BOUNDS[name][0] if limit is None else min(_BOUNDS[name][0], limit)
        if not _is_finite(value) or abs(value) > largest:
            return "%s.%s is %s; the limit is %s" % (
                kind,
                name,
                _show(value),
                _bound_text(name, limit),
            )
    return None


def seq_problem(seq, last_seq):
    """Why a command's ``seq`` is refused (a sentence naming the window), or None.

    ``last_seq`` is the highest seq taken from this controller, 0 before its first
    command: the first one may start anywhere (a controller that outlived an agent
    restart goes on counting), every later one at most SEQ_WINDOW above the last.
    A seq at or below ``last_seq`` is a duplicate, not a problem.
    """
    if last_seq > 0 and seq > last_seq + SEQ_WINDOW:
        return "seq %s is outside the window: at most %d (the last seq %d + %d)" % (
            _show(seq),
            last_seq + SEQ_WINDOW,
            last_seq,
            SEQ_WINDOW,
        )
    if seq > MAX_SEQ:
        return "seq %s is above %d (2**53 - 1), the largest the protocol carries" % (
            _show(seq),
            MAX_SEQ,
        )
    return None
