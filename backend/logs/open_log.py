"""Open any supported log by what it contains, not by what it is called.

Uploaded files lose their names and CARMEN logs travel as ``.log``, ``.clf`` or
``.gz``, so the first non-blank line (decompressed if the file is gzip) decides:

* a JSON object → our JSON Lines log (its reader explains a wrong header);
* a CARMEN message name (``ODOM``, ``FLASER``, ``PARAM``, ...) or a ``#`` comment → CARMEN;
* at least 25 numbers → a BreezySLAM ``.dat`` log.
"""

from __future__ import annotations

import zlib
from pathlib import Path

from backend.logs.base import LogFormatError, RecordedLog
from backend.logs.breezy import read_breezy_log
from backend.logs.carmen import is_gzip, open_text, read_carmen_log
from backend.logs.jsonl import read_jsonl_log
from backend.logs.text_lines import numbered_lines

SUPPORTED_FORMATS = (
    "ev3slam JSON Lines (.jsonl), CARMEN (.log, .clf, optionally gzip-compressed) "
    "and BreezySLAM (.dat)"
)
CARMEN_MESSAGES = frozenset(
    {
        "ODOM",
        "FLASER",
        "RLASER",
        "PARAM",
        "SYNC",
        "NEFF",
        "TRUEPOS",
        "ROBOTLASER1",
        "ROBOTLASER2",
        "RAWLASER1",
        "RAWLASER2",
        "GPSNMEA",
    }
)
BREEZY_MIN_TOKENS = 25
SNIFF_MAX_LINES = 1000  # blank lines skipped before giving up


def open_log(path: str | Path) -> RecordedLog:
    """Open a recorded run in any supported format; LogFormatError if it is none of them."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"log file not found: {path}")
    if path.is_dir():
        raise IsADirectoryError(f"expected a log file, got a directory: {path}")
    kind, line_number = sniff_log_format(path)
    if kind == "jsonl":
        if is_gzip(path):
            raise LogFormatError(
                path, line_number, "gzip-compressed ev3slam logs are not supported; decompress it"
            )
        return read_jsonl_log(path)
    if kind == "carmen":
        return read_carmen_log(path)
    if kind == "breezy":
        if is_gzip(path):
            raise LogFormatError(
                path,
                line_number,
                "gzip-compressed BreezySLAM logs are not supported; decompress it",
            )
        return read_breezy_log(path)
    raise LogFormatError(
        path, line_number, f"not a log this program reads; it reads {SUPPORTED_FORMATS}"
    )


def sniff_log_format(path: str | Path) -> tuple[str, int]:
    """("jsonl" | "carmen" | "breezy" | "unknown", number of the line that decided)."""
    with open_text(path) as stream:
        try:
            for line_number, line in numbered_lines(stream, path):
                tokens = line.split()
                if tokens:
                    return _kind(line, tokens), line_number
                if line_number >= SNIFF_MAX_LINES:
                    break
        except (OSError, EOFError, zlib.error) as error:  # corrupt gzip stream
            raise LogFormatError(path, 1, f"cannot decompress the file ({error})") from None
    raise LogFormatError(path, 1, f"the file is empty; supported formats: {SUPPORTED_FORMATS}")


def _kind(line: str, tokens: list[str]) -> str:
    if line.lstrip().startswith("{"):
        return "jsonl"
    if tokens[0].startswith("#") or tokens[0] in CARMEN_MESSAGES:
        return "carmen"
    if len(tokens) >= BREEZY_MIN_TOKENS and all(_is_number(tok) for tok in tokens):
        return "breezy"
    return "unknown"


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True
