"""A session that carries on after a restart: its run rebuilt from its own log.

Every step of a session is a line of ``sessions/<id>/log.jsonl``, flushed as it is
taken, so a session that was running or paused when the server stopped (a crash, a
kill -9, a restart) can go on from there. :class:`ResumedRun` replays every logged
step through a new engine with the session's settings and seed. The engine draws its
random numbers only inside ``update`` (the motion model, the resampling), and nothing
else a live run does between two updates (the policy, the snapshots, the viewers)
touches its generator, so after the last logged step it is in the state the live
engine was in, which is also the state ``python -m backend slam`` reaches on the log.
Then the source carries on from the last logged step:

- the simulator's robot stands where the last scan was taken (the log's ``truth``), its
  odometry and clock going on from that scan; the moves made after it were never
  logged, so the first new step scans there once more;
- a replay reads its log past the steps already played.

New steps are appended to the same log (a last line cut short by the crash is cut off
first), so the log stays one run, and a replay of it gives the map the session shows.

Not in the log, so not restored: the policy's own state (a new instance starts from
the last step; e.g. the explorer's blacklist of unreachable frontiers is empty again),
a go-to goal, the bump count, and the simulator's noise, drawn afresh from the seed.
An EV3 session is not rebuilt: its token is never stored, so it could not reconnect.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from backend.links.base import LinkError
from backend.links.sim_link import open_sim_link
from backend.logs.base import LogHeader
from backend.logs.jsonl import LogWriter, parse_header, read_jsonl_log
from backend.service.session_run import SessionRun
from backend.service.session_state import SessionState
from backend.slam.observation import Observation

_TAIL_BLOCK_BYTES = 64 * 1024  # the log's end is searched backwards in blocks this large


class ResumedRun(SessionRun):
    """A run that appends to the session's existing log and is rebuilt from it (:meth:`rebuild`).

    Constructing it is cheap (the log's header is read, a cut-off last line cut); the
    replay is :meth:`rebuild`, seconds for thousands of scans, which the session runs in
    a worker before its first step. A log with no complete header line (the server
    stopped as the session was created) is begun afresh: there was no step to keep.
    """

    def _open_log(self, log_path: Path, header: LogHeader) -> tuple[IO[str], LogWriter]:
        self._log_path = log_path  # read again by rebuild()
        if not log_path.is_file():
            return super()._open_log(log_path, header)
        cut_off_partial_line(log_path)
        with log_path.open("r", encoding="utf-8", errors="replace") as stream:
            first = stream.readline()
        if not first:  # the crash cut the header itself
            return super()._open_log(log_path, header)
        logged = parse_header(log_path, 1, first)  # LogFormatError: not ours to go on with
        if logged.sensor.to_header() != header.sensor.to_header():
            raise ValueError("the log was recorded with another sensor than the session's")
        stream = log_path.open("a", encoding="utf-8")
        return stream, _StepAppender(stream, header)

    def rebuild(self, cancelled: Callable[[], bool] = lambda: False) -> bool:
        """Replay every logged step through the engine (and the live view), then put the
        source where the log ends; False if ``cancelled`` stopped it first (the session is
        closing). LogFormatError for a log that cannot be replayed."""
        logged = read_jsonl_log(self._log_path)
        steps = logged.steps
        last: Observation | None = None
        try:
            for observation in steps:
                if cancelled():
                    return False
                estimate = self.engine.update(observation)
                self.steps += 1
                self._record_estimate(observation, estimate, SessionState.PAUSED)
                last = observation
        finally:
            close = getattr(steps, "close", None)
            if close is not None:
                close()
        if last is not None:
            self._carry_on_after(last)
        return True

    def _carry_on_after(self, last: Observation) -> None:
        """The source goes on from the last logged step (see the module docstring)."""
        source = self.source
        if source.kind == "sim":
            if source.world is None:
                raise ValueError("a simulator session without its world cannot carry on")
            placed = open_sim_link(
                source.world, sensor_kind=self.config.sensor, seed=self.config.seed, after=last
            )
            source.link.close()
            source.link = placed
        elif source.kind == "replay":
            try:
                for _ in range(self.steps):
                    source.link.scan()
            except LinkError:
                pass  # the replayed log is shorter than this one: the next step ends the run


class _StepAppender(LogWriter):
    """A LogWriter for a log that already has its header: it writes steps only."""

    def __init__(self, stream: IO[str], header: LogHeader) -> None:  # no super(): no header
        self._stream = stream
        self._beam_count = header.sensor.beam_count


def cut_off_partial_line(log_path: Path) -> None:
    """Make the log end with a whole line before steps are appended to it.

    The writer flushes whole lines, so a crash can only leave the last one without its
    newline. The reader takes such a line for a step if it is complete JSON and ignores
    it otherwise (``jsonl._cut_off_by_a_crash``); here the first kind gets its newline,
    the second is cut off, so the log reads as before, and appended lines start afresh.
    """
    with log_path.open("r+b") as stream:
        size = stream.seek(0, os.SEEK_END)
        line_start = _after_last_newline(stream, size)
        if line_start == size:
            return
        stream.seek(line_start)
        tail = stream.read()
        try:
            json.loads(tail.decode("utf-8", errors="replace"))
        except json.JSONDecodeError:
            stream.truncate(line_start)
            return
        stream.write(b"\n")


def _after_last_newline(stream: IO[bytes], size: int) -> int:
    """Where the last line of the file begins (0 if it has no newline)."""
    end = size
    while end > 0:
        start = max(0, end - _TAIL_BLOCK_BYTES)
        stream.seek(start)
        found = stream.read(end - start).rfind(b"\n")
        if found >= 0:
            return start + found + 1
        end = start
    return 0


# ------------------------------------------------------------------- what the user is told


def rebuilding_note(was: SessionState) -> str:
    return f"the server stopped while this session was {was}; it is being rebuilt from its log"


def rebuilt_note(was: SessionState, steps: int) -> str:
    return (
        f"the server stopped while this session was {was}; it was rebuilt from its log at "
        f"step {steps} and waits paused: Start carries on"
    )


def ended_note(was: SessionState, why: str, snapshot_at: float | None) -> str:
    """Why a session that was active cannot carry on, and what of it is left."""
    saved = (
        f"its last snapshot ({time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime(snapshot_at))})"
        " can be downloaded"
        if snapshot_at
        else "no map was saved"
    )
    return (
        f"the server stopped while this session was {was}; {why}; {saved}. "
        "Create a new session to continue."
    )
