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
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isfinite(value)


# field name -> (check, required, description for the error message)
_INT = (_is_int, "an integer")
_NUMBER = (_is_number, "a finite number")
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
        message = json.loads(text)  # str, not bytes: Python 3.5 cannot load bytes
    except ValueError as error:
        raise ProtocolError("bad_json", "not JSON: %s" % error)
    if not isinstance(message, dict):
        raise ProtocolError("bad_message", "a message must be a JSON object")
    if not isinstance(message.get("type"), str):
        raise ProtocolError("bad_message", "a message needs a string field 'type'")
    return message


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
        if not check(message[name]):
            raise ProtocolError(
                "bad_message", "%s.%s must be %s" % (kind, name, description), seq
            )
        if name in _POSITIVE and not message[name] > 0:
            raise ProtocolError("bad_message", "%s.%s must be positive" % (kind, name), seq)
    return message
