"""REST route for a session's figures step by step: the dashboard's plots and time slider.

``GET /api/sessions/{id}/history`` answers columns aligned with ``steps`` (see
docs/protocol.md): a live session's from its live view (``stats_history`` via
``LiveView.history_columns``), a session restored from storage from its last snapshot's
``history.json`` with the poses of its ``trajectory.csv``. ``?since=`` leaves out the steps
up to that one, so that a dashboard polls a running session cheaply.

Registered before the sessions' routes: their ``/sessions/{id}/{file_name}`` downloads would
take ``history`` for a file name.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from backend.service.dependencies import Sessions
from backend.service.live_view import POSE_DECIMALS
from backend.service.stats_history import (
    MAX_ROWS,
    StatsHistory,
    history_from_trajectory,
    read_history,
)

router = APIRouter(prefix="/api", tags=["sessions"])

TRAJECTORY_FILE = "trajectory.csv"

Column = list[float | None]


class HistoryOut(BaseModel):
    """The columns of a session's history; every list is as long as ``steps``."""

    session: str
    live: bool = Field(description="the session is live: its history may grow (poll with since)")
    stride: int = Field(
        description="rows are kept for every stride-th step and the newest; 1 until the "
        f"history holds {MAX_ROWS} rows, then it doubles (every other row goes)"
    )
    max_rows: int
    last_step: int | None = Field(description="the newest step of the whole history (any since)")
    steps: list[int] = Field(description="step indices, from 0, as the frames' step")
    robot_time_s: Column
    position_error_m: Column = Field(description="best pose vs. truth; null off the simulator")
    effective_sample_size: Column
    coverage: Column = Field(description="0…1 of the reachable floor; null off the simulator")
    scans_per_s: Column = Field(description="null where unknown (a run rebuilt after a restart)")
    known_area_m2: Column
    pose: list[list[float] | None] = Field(
        description="[x, y, theta] of the best path at each step, map frame, as the path "
        "stands now (later steps can still rewrite a live session's); null if unknown"
    )
    truth: list[list[float] | None] = Field(
        description="the true [x, y] in the map frame where the observations carry one"
    )


@router.get(
    "/sessions/{session_id}/history",
    response_class=JSONResponse,
    responses={200: {"model": HistoryOut}, 404: {}},
)
def session_history(
    sessions: Sessions,
    session_id: str,
    since: Annotated[
        int | None, Query(description="only the steps after this one (the last one you have)")
    ] = None,
) -> JSONResponse:
    """The session's figures step by step (position error, effective sample size, coverage,
    scans per second, known area) with the best path's pose at each step, for plots and a time
    slider; live sessions as they run, finished and restored ones from their last snapshot."""
    _, session = sessions.record(session_id)  # 404 if unknown
    folder = sessions.storage.session_map_dir(session_id)
    if session is not None:
        view = session.view
        view.history.adopt_saved(folder)  # a run rebuilt after a restart: what was saved
        columns = view.history_columns(since)
        max_rows = view.history.max_rows
    else:
        columns, max_rows = _saved_columns(folder, since)
    body = {"session": session_id, "live": session is not None, "max_rows": max_rows, **columns}
    return JSONResponse(body)


def _saved_columns(folder: Path, since: int | None) -> tuple[dict[str, Any], int]:
    """A stored session's history and poses, from its last snapshot. One saved before
    histories were kept gets its steps and robot times from its trajectory alone."""
    trajectory = _read_trajectory(folder / TRAJECTORY_FILE)
    history = read_history(folder)
    if history is None:
        history = history_from_trajectory(trajectory) if trajectory else StatsHistory()
    columns = history.columns(since)
    columns["pose"] = [
        [round(value, POSE_DECIMALS) for value in trajectory[step][1:]]
        if step < len(trajectory)
        else None
        for step in columns["steps"]
    ]
    return columns, history.max_rows


def _read_trajectory(path: Path) -> list[tuple[float, float, float, float]]:
    """The rows (t, x, y, theta) of a ``trajectory.csv``, one per step; [] if there is none.
    A row that does not parse ends it (it cannot be placed)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()[1:]
    except (OSError, UnicodeDecodeError):
        return []
    rows = []
    for line in lines:
        try:
            t, x, y, theta = (float(part) for part in line.split(","))
        except ValueError:
            break
        if not all(math.isfinite(v) for v in (x, y, theta)):
            break
        rows.append((t, x, y, theta))
    return rows
