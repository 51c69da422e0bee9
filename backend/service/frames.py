"""WebSocket protocol v1: binary frames from the server, JSON text messages from the browser.

A frame (all integers little-endian)::

    offset  size  field
    0       4     magic b"EV3F"
    4       1     protocol version (1)
    5       1     frame type: 1 snapshot, 2 update, 3 error
    6       2     reserved, 0
    8       4     length of the JSON metadata in bytes (UTF-8)
    12      4     offset of the binary area from the frame start (a multiple of 8)
    16      ...   JSON metadata, then zero padding up to the binary area
    ...     ...   binary sections, each starting at a multiple of 8 from the binary area

The metadata's ``sections`` list names each section with its ``dtype``
(``f32``, ``f64``, ``i32``, ``u8``), ``shape`` (row-major) and ``offset`` /
``nbytes`` within the binary area, so a reader needs no fixed section order
and typed arrays can view the buffer without copying. docs/protocol.md is the
full description; :func:`decode_frame` is the reference reader (the tests use it).
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.service.live_view import Changes

MAGIC = b"EV3F"
PROTOCOL_VERSION = 1
FRAME_TYPES = {"snapshot": 1, "update": 2, "error": 3}
FRAME_NAMES = {code: name for name, code in FRAME_TYPES.items()}
HEADER = struct.Struct("<4sBBHII")
ALIGN = 8
DTYPES: dict[str, np.dtype[Any]] = {
    "f32": np.dtype("<f4"),
    "f64": np.dtype("<f8"),
    "i32": np.dtype("<i4"),
    "u8": np.dtype("u1"),
}
DTYPE_NAMES = {dtype: name for name, dtype in DTYPES.items()}
TILE_LEVEL = 0  # every tile is a leaf of the quadtree at the map's resolution


class FrameError(ValueError):
    """Bytes that are not a valid protocol frame."""


@dataclass(frozen=True)
class Frame:
    type: str
    version: int
    meta: dict[str, Any]
    sections: dict[str, np.ndarray]


def _padded(length: int) -> int:
    return -(-length // ALIGN) * ALIGN


def encode_frame(frame_type: str, meta: dict[str, Any], sections: dict[str, np.ndarray]) -> bytes:
    """Lay out one frame: header, metadata (with the section table added), aligned sections."""
    table = []
    blobs = []
    offset = 0
    for name, array in sections.items():
        dtype = DTYPES[_dtype_name(array)]
        data = np.ascontiguousarray(array, dtype=dtype).tobytes()
        table.append(
            {
                "name": name,
                "dtype": DTYPE_NAMES[dtype],
                "shape": list(array.shape),
                "offset": offset,
                "nbytes": len(data),
            }
        )
        blobs.append(data + b"\0" * (_padded(len(data)) - len(data)))
        offset += _padded(len(data))
    text = json.dumps({**meta, "type": frame_type, "sections": table}, allow_nan=False)
    meta_bytes = text.encode("utf-8")
    binary_offset = _padded(HEADER.size + len(meta_bytes))
    header = HEADER.pack(
        MAGIC, PROTOCOL_VERSION, FRAME_TYPES[frame_type], 0, len(meta_bytes), binary_offset
    )
    padding = b"\0" * (binary_offset - HEADER.size - len(meta_bytes))
    return b"".join([header, meta_bytes, padding, *blobs])


def _dtype_name(array: np.ndarray) -> str:
    kind = array.dtype
    if kind == np.uint8:
        return "u8"
    if kind.kind in "iu":
        return "i32"
    if kind == np.float64:
        return "f64"
    return "f32"


def decode_frame(data: bytes) -> Frame:
    """Parse a frame back into its type, metadata and numpy sections (views copied out)."""
    if len(data) < HEADER.size:
        raise FrameError(f"frame is {len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, type_code, _, meta_length, binary_offset = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise FrameError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != PROTOCOL_VERSION:
        raise FrameError(f"protocol version {version}, this reader knows {PROTOCOL_VERSION}")
    if type_code not in FRAME_NAMES:
        raise FrameError(f"unknown frame type {type_code}")
    if (
        binary_offset % ALIGN
        or binary_offset < HEADER.size + meta_length
        or binary_offset > len(data)
    ):
        raise FrameError(f"bad binary offset {binary_offset}")
    meta = json.loads(data[HEADER.size : HEADER.size + meta_length].decode("utf-8"))
    sections = {}
    for entry in meta.get("sections", []):
        dtype = DTYPES[entry["dtype"]]
        start = binary_offset + int(entry["offset"])
        end = start + int(entry["nbytes"])
        if start % ALIGN or end > len(data):
            raise FrameError(f"section {entry['name']!r} lies outside the frame or is misaligned")
        shape = tuple(int(v) for v in entry["shape"])
        sections[entry["name"]] = np.frombuffer(data[start:end], dtype=dtype).reshape(shape).copy()
    return Frame(FRAME_NAMES[type_code], int(version), meta, sections)


def encode_error(detail: str, **extra: Any) -> bytes:
    """An error frame: the connection stays open; ``detail`` says what was wrong."""
    return encode_frame("error", {"protocol": PROTOCOL_VERSION, "detail": detail, **extra}, {})


def encode_changes(changes: Changes, session_id: str, world: dict[str, Any] | None = None) -> bytes:
    """A snapshot frame (``changes.full``) or an update frame with only what is new."""
    latest = changes.latest
    meta: dict[str, Any] = {
        "protocol": PROTOCOL_VERSION,
        "session": session_id,
        "seq": changes.seq,
        "epoch": changes.epoch,
        "state": changes.state,
        "stats": nan_to_none(changes.stats),
        "step": latest.step if latest else None,
        "t": latest.t if latest else None,
        "pose": list(latest.best_pose) if latest else None,
        "mean_pose": list(latest.mean_pose) if latest else None,
        "truth": list(latest.truth_map) if latest and latest.truth_map else None,
        "trajectory_from": changes.trajectory_from,
        "trajectory_length": changes.trajectory_from + len(changes.trajectory),
        "tile": {
            "size": changes.tile_size,
            "resolution_m": changes.resolution_m,
            "level": TILE_LEVEL,
        },
    }
    if changes.full:
        meta["world"] = world
    sections: dict[str, np.ndarray] = {}
    if latest is not None:
        sections["particles"] = latest.particles
        sections["scan"] = latest.scan_points_m
    sections["trajectory"] = changes.trajectory
    if latest is not None and latest.truth_map is not None:  # the simulator: the true path too
        sections["truth_trajectory"] = changes.truth_trajectory
    sections["odometry_trajectory"] = changes.odometry_trajectory
    size = changes.tile_size
    sections["tile_xy"] = np.array([(t.tx, t.ty) for t in changes.tiles], dtype=np.int32).reshape(
        -1, 2
    )
    cells = np.zeros((len(changes.tiles), size, size), dtype=np.uint8)
    for index, tile in enumerate(changes.tiles):
        cells[index] = tile.cells
    sections["tile_cells"] = cells
    if changes.goal_path is not None:  # a go-to goal is being driven to
        sections["goal_path"] = changes.goal_path.reshape(-1, 2)
    return encode_frame("snapshot" if changes.full else "update", meta, sections)


def nan_to_none(stats: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: unknown figures travel as null (in frames, REST answers and stats.json)."""
    return {
        key: (None if isinstance(value, float) and not math.isfinite(value) else value)
        for key, value in stats.items()
    }


MAX_CLIENT_MESSAGE_CHARS = 4096  # the largest message a browser sends is about 100


def parse_client_message(text: str) -> dict[str, Any]:
    """Check a browser message; ValueError says what is wrong with it (sent as an error frame)."""
    if len(text) > MAX_CLIENT_MESSAGE_CHARS:
        raise ValueError(
            f"message is {len(text)} characters; a control or teleop message is a small JSON "
            f"object (at most {MAX_CLIENT_MESSAGE_CHARS})"
        )
    try:
        message = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"message is not JSON ({error.msg} at character {error.pos})") from None
    except RecursionError:
        raise ValueError("message nests too deeply; send a flat JSON object") from None
    if not isinstance(message, dict):
        raise ValueError(
            'message must be a JSON object such as {"type": "control", "action": "start"}'
        )
    kind = message.get("type")
    if kind == "control":
        if not isinstance(message.get("action"), str):
            raise ValueError(
                'a control message needs "action": start, pause, step, stop, reset, speed, '
                "go_to or cancel_goal"
            )
    elif kind == "teleop":
        if not isinstance(message.get("command"), str):
            raise ValueError('a teleop message needs "command": forward, back, left, right or stop')
    elif kind == "ping":
        pass
    else:
        raise ValueError(f'unknown message type {kind!r}; use "control", "teleop" or "ping"')
    return message
