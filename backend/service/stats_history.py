"""A session's figures step by step, for the dashboard's plots and its time slider.

One row per step: the step (its index, from 0, as the frames' ``step``), the robot time,
the position error against the truth (simulator only), the effective sample size, the
coverage (simulator only), the scans per second and the known area, and the true x, y in
the map frame where the observations carry the truth. The live view records the row of a
step from the status it is given after the engine update, and from every status after that
until the next update (``LiveView.set_status``: the last word on a step stands, such as the
figures of the map redrawn when a run ends), so the session's code records nothing itself.

Bounded: at most :data:`MAX_ROWS` rows. When one more would pass it, every other row goes
and from then on only every ``stride``-th step is kept (the stride doubles each time), plus
always the newest step, so that the plots end where the run is. A 100,000-step session (the
service's step limit) ends with about 12,500 rows, one every 8 steps; a row costs 72 bytes.
The dashboard applies the same rule to what it holds (``frontend/src/plots.ts``).

Saved beside the map files as ``history.json`` (``snapshots.write_snapshot``), so that a
finished session, or one restored after a restart, still has it. A session restored after a
restart is rebuilt from its log through the engine (``session_restore``), which records its
rows again: the same steps, poses, errors and sample sizes (the rebuild replays the live run
exactly), but no scans per second (the rebuild is not the robot's pace) and coverage only
where the rebuild measured it. :meth:`StatsHistory.adopt_saved` gives such rows back what
``history.json`` had, where the saved row is the same step at the same robot time with the
same sample size: the same run.
"""

from __future__ import annotations

import bisect
import json
import math
import threading
from array import array
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

HISTORY_FILE = "history.json"
HISTORY_FORMAT = "ev3slam-stats-history"
HISTORY_VERSION = 1
MAX_ROWS = 20_000

# The figures of a row, as the session's stats name them, and the decimals they are kept to
# (the stats' precision is far beyond what a plot shows; rounding keeps history.json small).
FIGURES: dict[str, int] = {
    "robot_time_s": 3,
    "position_error_m": 4,
    "effective_sample_size": 2,
    "coverage": 4,
    "scans_per_s": 2,
    "known_area_m2": 4,
}
TRUTH_DECIMALS = 4
# A row: step, the figures, truth x, truth y; NaN where not known.
_WIDTH = 1 + len(FIGURES) + 2
_TIME = 1 + list(FIGURES).index("robot_time_s")
_ESS = 1 + list(FIGURES).index("effective_sample_size")
_RATE = 1 + list(FIGURES).index("scans_per_s")
_TRUTH = 1 + len(FIGURES)

Row = tuple[float, ...]


class HistoryFileError(ValueError):
    """A ``history.json`` that is not one."""


class StatsHistory:
    """The rows of one run (a reset starts a new history); safe to use from several threads."""

    def __init__(self, max_rows: int = MAX_ROWS) -> None:
        if max_rows < 2:
            raise ValueError("a history keeps at least 2 rows")
        self.max_rows = max_rows
        self._lock = threading.Lock()
        self._stride = 1
        self._rows = array("d")  # flat, _WIDTH values per row, in step order
        self._adopted = False  # adopt_saved has looked at the saved file
        self._saved: dict[int, Row] | None = None  # its rows, until the run has passed them
        self._saved_last = -1

    # ------------------------------------------------------------------ recording

    def record(
        self,
        step: int,
        stats: Mapping[str, Any],
        truth_xy: tuple[float, float] | None = None,
    ) -> bool:
        """Take the figures of ``step`` from ``stats`` (as ``SessionRun.stats`` makes them: NaN
        or None where unknown, a figure left out where it has no meaning). Figures given again
        for the newest step replace its row (the last word on a step: e.g. the known area once
        the map is redrawn at the end of a run); False for a step older than the newest."""
        row = [float(step)]
        for name, decimals in FIGURES.items():
            row.append(_rounded(stats.get(name), decimals))
        truth = truth_xy if truth_xy is not None else (math.nan, math.nan)
        row.extend(_rounded(value, TRUTH_DECIMALS) for value in truth)
        with self._lock:
            count = len(self._rows) // _WIDTH
            newest = int(self._rows[(count - 1) * _WIDTH]) if count else -1
            if step < newest:
                return False
            taken = self._from_saved(tuple(row))
            if step == newest:
                if truth_xy is None:  # the same step has the same truth: keep it
                    taken = (*taken[:_TRUTH], *self._rows[(count - 1) * _WIDTH + _TRUTH :])
                self._rows[(count - 1) * _WIDTH :] = array("d", taken)
            else:
                self._append(taken)
        return True

    def merge_rows(self, rows: Sequence[Row]) -> None:
        """Take rows another history recorded (a session's worker process keeps the original,
        and sends its rows from its newest one sent before): rows of newer steps are
        appended, one of the newest step replaces it, older ones are already here."""
        with self._lock:
            for row in rows:
                count = len(self._rows) // _WIDTH
                newest = int(self._rows[(count - 1) * _WIDTH]) if count else -1
                step = int(row[0])
                if step == newest:
                    self._rows[(count - 1) * _WIDTH :] = array("d", row)
                elif step > newest:
                    self._append(tuple(row))

    def _append(self, row: Row) -> None:
        count = len(self._rows) // _WIDTH
        if count and int(self._rows[(count - 1) * _WIDTH]) % self._stride:
            del self._rows[(count - 1) * _WIDTH :]  # the newest row was kept only as the newest
        self._rows.extend(row)
        if len(self._rows) // _WIDTH > self.max_rows:
            self._decimate()

    def _decimate(self) -> None:
        """Every other row goes: keep the steps on the doubled stride, and the newest."""
        self._stride *= 2
        count = len(self._rows) // _WIDTH
        kept = array("d")
        for index in range(count):
            start = index * _WIDTH
            if index == count - 1 or int(self._rows[start]) % self._stride == 0:
                kept.extend(self._rows[start : start + _WIDTH])
        self._rows = kept

    # ------------------------------------------------------------------ reading

    @property
    def stride(self) -> int:
        """Rows are kept for every ``stride``-th step (and the newest): 1 until MAX_ROWS."""
        return self._stride

    @property
    def last_step(self) -> int | None:
        with self._lock:
            count = len(self._rows) // _WIDTH
            return int(self._rows[(count - 1) * _WIDTH]) if count else None

    def __len__(self) -> int:
        return len(self._rows) // _WIDTH

    def rows(self, since: int | None = None, until: int | None = None) -> list[Row]:
        """The rows of steps after ``since`` and up to ``until`` (both optional)."""
        with self._lock:
            first = 0 if since is None else self._end(since)
            end = len(self._rows) // _WIDTH if until is None else self._end(until)
            flat = self._rows[first * _WIDTH : max(first, end) * _WIDTH].tolist()
        return [tuple(flat[i : i + _WIDTH]) for i in range(0, len(flat), _WIDTH)]

    def _end(self, step: int) -> int:
        """The number of rows of steps up to ``step`` (under the lock; steps ascend)."""
        values = self._rows
        return bisect.bisect_right(
            range(len(values) // _WIDTH), float(step), key=lambda index: values[index * _WIDTH]
        )

    def columns(self, since: int | None = None, until: int | None = None) -> dict[str, Any]:
        """The rows as JSON columns (see :func:`columns_of`); ``last_step`` is the newest step
        up to ``until``, whatever ``since`` leaves out."""
        rows = self.rows(since, until)
        with self._lock:
            count = len(self._rows) // _WIDTH
            end = count if until is None else self._end(until)
            last_step = int(self._rows[(end - 1) * _WIDTH]) if end else None
        return columns_of(rows, self.stride, last_step)

    def to_json(self, until: int | None = None) -> bytes:
        """What ``history.json`` holds: the rows up to step ``until``."""
        document = {
            "format": HISTORY_FORMAT,
            "version": HISTORY_VERSION,
            "max_rows": self.max_rows,
            **self.columns(until=until),
        }
        return json.dumps(document, separators=(",", ":"), allow_nan=False).encode()

    @classmethod
    def from_json(cls, data: bytes | str) -> StatsHistory:
        """A history read back from :meth:`to_json` (with the bound it was kept to);
        HistoryFileError if it is not one."""
        try:
            document = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise HistoryFileError(f"not JSON: {error}") from None
        if not isinstance(document, dict) or document.get("format") != HISTORY_FORMAT:
            raise HistoryFileError(f"not a {HISTORY_FORMAT} file")
        if document.get("version") != HISTORY_VERSION:
            raise HistoryFileError(f"version {document.get('version')!r}, not {HISTORY_VERSION}")
        try:
            history = cls(int(document.get("max_rows", MAX_ROWS)))
            history._stride = max(1, int(document.get("stride", 1)))
            steps = document["steps"]
            figures = [document[name] for name in FIGURES]
            truth = document["truth"]
            if any(len(column) != len(steps) for column in (*figures, truth)):
                raise ValueError("columns of different lengths")
            for index, step in enumerate(steps):
                row = [float(int(step))]
                row.extend(_number(column[index]) for column in figures)
                xy = truth[index]
                row.extend((_number(xy[0]), _number(xy[1])) if xy is not None else (math.nan,) * 2)
                history._rows.extend(row)
        except (KeyError, IndexError, TypeError, ValueError) as error:
            raise HistoryFileError(f"its columns do not line up ({error!r})") from None
        return history

    # ------------------------------------------------------- the saved file, after a restart

    def adopt_saved(self, folder: Path) -> None:
        """Once: read ``folder``'s ``history.json`` and give rows of a rebuilt run (no scans per
        second) the saved figures of the same step, now and as they are recorded (see the module
        docstring). A missing or broken file is left alone."""
        with self._lock:
            if self._adopted:
                return
            self._adopted = True
        saved = read_history(folder)
        if saved is None:
            return
        by_step = {int(row[0]): row for row in saved.rows()}
        with self._lock:
            self._saved, self._saved_last = by_step, max(by_step, default=-1)
            for index in range(len(self._rows) // _WIDTH):
                start = index * _WIDTH
                own = tuple(self._rows[start : start + _WIDTH])
                self._rows[start : start + _WIDTH] = array("d", self._from_saved(own))

    def _from_saved(self, row: Row) -> Row:
        """The saved row of the same run for a rebuilt ``row``, or ``row`` (under the lock)."""
        saved_rows = self._saved
        if saved_rows is None:
            return row
        step = int(row[0])
        if step > self._saved_last or not math.isnan(row[_RATE]):
            self._saved = None  # past what was saved, or a live step: the rebuild is over
            return row
        saved = saved_rows.get(step)
        if saved is None:
            return row
        same_run = _same(row[_TIME], saved[_TIME], 1e-3) and _same(row[_ESS], saved[_ESS], 1e-2)
        return saved if same_run else row


def read_history(folder: Path) -> StatsHistory | None:
    """The ``history.json`` of a snapshot folder, or None if it is missing or unreadable."""
    try:
        return StatsHistory.from_json((folder / HISTORY_FILE).read_bytes())
    except (OSError, HistoryFileError):
        return None


def columns_of(rows: Sequence[Row], stride: int, last_step: int | None) -> dict[str, Any]:
    """Rows as the route's columns: ``steps``, one list per figure (null where unknown) and
    ``truth`` ([x, y] or null), with the ``stride`` and the newest step of the whole history."""
    table = np.array(rows, dtype=np.float64).reshape(-1, _WIDTH)
    unknown = np.isnan(table)
    cells = table.astype(object)
    cells[unknown] = None  # JSON has no NaN
    columns: dict[str, Any] = {
        "stride": stride,
        "last_step": last_step,
        "steps": table[:, 0].astype(np.int64).tolist(),
    }
    for offset, name in enumerate(FIGURES, start=1):
        columns[name] = cells[:, offset].tolist()
    truth = table[:, _TRUTH : _TRUTH + 2].tolist()
    columns["truth"] = [
        None if missing else xy for xy, missing in zip(truth, unknown[:, _TRUTH], strict=True)
    ]
    return columns


def history_from_trajectory(trajectory: Sequence[Sequence[float]]) -> StatsHistory:
    """A history of steps and robot times only, from a trajectory of (t, x, y, theta) rows, one
    per step: what a session saved before histories were kept still offers the time slider."""
    history = StatsHistory()
    for step, row in enumerate(trajectory):
        history.record(step, {"robot_time_s": row[0]})
    return history


def _rounded(value: object, decimals: int) -> float:
    if value is None or isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    number = float(value)
    return round(number, decimals) if math.isfinite(number) else math.nan


def _number(value: object) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{value!r} is not a number")
    return float(value)


def _same(a: float, b: float, tolerance: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tolerance
