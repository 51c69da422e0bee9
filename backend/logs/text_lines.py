"""Reading a log's lines with bounds, so that a small upload cannot cost gigabytes.

A gzip file of 1 MB can inflate to a gigabyte of text with no line break; a reader
that asks for "the next line" would hold all of it. Here a line longer than
``MAX_LINE_CHARS`` and a text longer than ``MAX_TEXT_CHARS`` (after decompressing) are
refused with the line where it happened, having held at most one line.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import IO

from backend.logs.base import LogFormatError

# The longest line of a supported log: a 1000-beam CARMEN FLASER is about 10,000
# characters, a BreezySLAM line 3,500, an ev3slam step a few hundred.
MAX_LINE_CHARS = 256 * 1024
MAX_TEXT_CHARS = 1024 * 1024 * 1024  # 1 GiB of text: the Intel log inflates to 1.7 MB
MAX_POSITION_M = 100_000.0  # odometry and poses further out are an error, not a robot


def numbered_lines(stream: IO[str], path: str | Path) -> Iterator[tuple[int, str]]:
    """(line number from 1, line) for every line of ``stream``, within the bounds above."""
    total_chars = 0
    line_number = 0
    while True:
        line = stream.readline(MAX_LINE_CHARS + 1)
        if not line:
            return
        line_number += 1
        if len(line) > MAX_LINE_CHARS:
            raise LogFormatError(
                path,
                line_number,
                f"the line goes on for more than {MAX_LINE_CHARS // 1024} KB without a line "
                "break; a log holds one record per line — is this the right file?",
            )
        total_chars += len(line)
        if total_chars > MAX_TEXT_CHARS:
            raise LogFormatError(
                path,
                line_number,
                f"the log holds more than {MAX_TEXT_CHARS // 1024**3} GiB of text (after "
                "decompressing); replay a shorter part of it",
            )
        yield line_number, line


def check_position(path: str | Path, line_number: int, what: str, x: float, y: float) -> None:
    """LogFormatError for a position so far out that it cannot be a robot's (in metres)."""
    if abs(x) > MAX_POSITION_M or abs(y) > MAX_POSITION_M:
        raise LogFormatError(
            path,
            line_number,
            f"{what} ({x:g}, {y:g}) is more than {MAX_POSITION_M / 1000:g} km from the origin; "
            "positions are in metres",
        )
