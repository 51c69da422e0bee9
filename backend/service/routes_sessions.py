"""REST routes for sessions (create, list, inspect, control, delete), their downloads, and logs."""

from __future__ import annotations

import zlib
from typing import Annotated, Any, Literal

from fastapi import APIRouter, File, HTTPException, Query, Request, UploadFile
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from backend.links.ev3_link import DEFAULT_AGENT_PORT
from backend.service.dependencies import Sessions
from backend.service.errors import ServiceError
from backend.service.routes_worlds import CreatedOut
from backend.service.session import Session
from backend.service.session_run import SessionConfig
from backend.service.session_state import FinishReason, SessionState
from backend.service.snapshots import (
    MAP_FILES,
    MEDIA_TYPES,
    QUADTREE_FILE,
    ZIP_FILE,
    restore_quadtree,
)
from backend.service.storage import SessionRecord
from backend.slam.settings import SlamSettings

router = APIRouter(prefix="/api", tags=["sessions"])

DOWNLOADS = (*MAP_FILES, "log.jsonl", ZIP_FILE)
THUMBNAIL_FILE = "thumbnail.png"
BULK_DELETE_STATES = (SessionState.FINISHED, SessionState.FAILED)


class SessionIn(BaseModel):
    """A new session: ``world_id`` to simulate, ``log_id`` to replay a log (no policy then),
    or ``"source": "ev3"`` with ``host``, ``port`` and ``token`` to drive a real EV3."""

    source: Literal["sim", "log", "ev3"] | None = Field(
        None, description="default: sim with world_id, log with log_id"
    )
    world_id: str | None = Field(None, description="a world id from GET /api/worlds")
    log_id: str | None = Field(None, description="a log from POST /api/logs, or a session id")
    host: str | None = Field(None, description="EV3 only: the brick's address")
    port: int = Field(
        DEFAULT_AGENT_PORT, ge=1, le=65535, description="EV3 only: the agent's TCP port"
    )
    token: str | None = Field(None, description="EV3 only: the agent's token (never stored)")
    particles: int = Field(
        SlamSettings.particles, description="particle count (bounded by the server)"
    )
    policy: Literal["explore", "wall-follow", "teleop"] = Field(
        "explore",
        description="explore (frontier exploration: finishes when no reachable frontier is "
        "left), wall-follow (the student project's routine) or teleop (driven by commands)",
    )
    mode: Literal["rbpf", "single"] = "rbpf"
    rectilinear_walls: bool | None = Field(
        None,
        description="the walls meet at right angles, so every straight wall fixes the heading "
        "modulo 90 degrees; default: yes for IR and ultrasonic, no for lidar",
    )
    sensor: Literal["ir", "ultrasonic", "lidar"] = "ir"
    seed: int = Field(1, ge=0, lt=2**32, description="seed for every random draw")
    max_steps: int = Field(1000, description="the session finishes after this many scans")
    speed: float = Field(
        0.0, ge=0.0, allow_inf_nan=False, description="real-time factor; 0 = as fast as possible"
    )
    autostart: bool = Field(False, description="start running at once (subject to the 429 limit)")
    auto_resume: bool = Field(
        True,
        description="EV3 only: a session that went disconnected while running, its link "
        "lost, runs on by itself once the link is back; false: it waits for start",
    )


class ControlIn(BaseModel):
    action: Literal[
        "start", "pause", "step", "stop", "reset", "speed", "teleop", "go_to", "cancel_goal"
    ]
    speed: float | None = Field(None, description="for action 'speed': the real-time factor")
    command: str | None = Field(
        None, description="for action 'teleop': forward/back/left/right/stop"
    )
    x: float | None = Field(None, description="for action 'go_to': the goal's x (m, map frame)")
    y: float | None = Field(None, description="for action 'go_to': the goal's y (m, map frame)")


class SessionOut(BaseModel):
    id: str
    world_id: str | None
    log_id: str | None
    state: SessionState
    finish_reason: FinishReason | None = Field(
        description="why a finished session finished: explored (the policy is done), "
        "step limit, stopped, end of log (a replay played its whole log); null otherwise"
    )
    steps: int
    settings: dict[str, Any]
    stats: dict[str, Any] = Field(
        description="steps, scans_per_s, effective_sample_size, robot_time_s, known_area_m2, "
        "finish_reason, goal (the last go-to goal: x, y, status, detail, remaining_m; or null); "
        "in the simulator also position_error_m (estimate vs. truth), coverage, bumps; "
        "for an EV3 link_connected, link_error; for teleop sessions teleop (pending, playing, "
        "busy_s, last_s)"
    )
    error: str | None
    live: bool = Field(description="false for sessions restored from storage (download only)")
    snapshot_at: float | None = Field(description="Unix time of the last saved map snapshot")
    saving_map: bool = Field(
        description="a snapshot (after a pause, step or stop, or a periodic one) is still "
        "writing its files; the downloads wait for it"
    )
    created: float
    updated: float
    websocket_url: str
    downloads: dict[str, str]
    source: Literal["sim", "log", "ev3"] = Field(
        description="what the session runs on: sim (the simulator), log (a replay), ev3"
    )
    viewers: int = Field(description="WebSocket viewers attached now (0 for stored sessions)")
    reason: str | None = Field(
        description="one line for the sessions panel: the finish reason of a finished session, "
        "the error of a failed or disconnected one, why a paused one paused (the disk is full, "
        "nobody watched it, it was restored) or null; else null"
    )
    thumbnail_url: str = Field(
        description="a small PNG of the map (404 while a replay or an EV3 has none yet); its "
        "query changes when the picture may have"
    )

    @classmethod
    def of(cls, record: SessionRecord, session: Session | None) -> SessionOut:
        return cls(
            **vars(record),
            live=session is not None,
            saving_map=session is not None and session.saving_map,
            websocket_url=f"/ws/sessions/{record.id}",
            downloads={name: f"/api/sessions/{record.id}/{name}" for name in DOWNLOADS},
            source=record.source,
            viewers=session.viewers if session is not None else 0,
            reason=panel_reason(record),
            thumbnail_url=f"/api/sessions/{record.id}/{THUMBNAIL_FILE}?v={_version(record)}",
        )


class DeletedOut(BaseModel):
    deleted: list[str] = Field(description="the ids of the sessions deleted, oldest first")


def panel_reason(record: SessionRecord) -> str | None:
    """The one line a sessions panel shows beside the state (see ``SessionOut.reason``)."""
    if record.state is SessionState.FINISHED:
        return str(record.finish_reason) if record.finish_reason is not None else record.error
    if record.state in (SessionState.FAILED, SessionState.DISCONNECTED, SessionState.PAUSED):
        return record.error
    return None


def _version(record: SessionRecord) -> str:
    """A short tag of what a thumbnail shows: it changes with the steps, the snapshot and
    the state, so that a browser fetches the picture again only when it may have changed."""
    seen = f"{record.steps}:{record.snapshot_at}:{record.updated}:{record.state}"
    return f"{zlib.crc32(seen.encode()):08x}"


@router.post("/sessions", status_code=201, response_model=CreatedOut, responses={429: {}, 404: {}})
async def create_session(sessions: Sessions, body: SessionIn) -> CreatedOut:
    """Create a session (state ``created``); start it with the control route or ``autostart``."""
    config = SessionConfig(
        world_id=body.world_id,
        log_id=body.log_id,
        particles=body.particles,
        mode=body.mode,
        rectilinear_walls=body.rectilinear_walls,
        policy=body.policy,
        seed=body.seed,
        max_steps=body.max_steps,
        speed=body.speed,
        sensor=body.sensor,
        source=body.source
        or ("log" if body.log_id is not None and body.world_id is None else "sim"),
        ev3_host=body.host if body.source == "ev3" else None,
        ev3_port=body.port if body.source == "ev3" else None,
        auto_resume=body.auto_resume,
    )
    if body.autostart:
        sessions.check_room_to_start()  # before a session is made that could not run
    # Opening the simulator or connecting to an EV3 takes a moment: not on the event loop.
    session = await run_in_threadpool(
        lambda: sessions.create(config, ev3_token=body.token if body.source == "ev3" else None)
    )
    if body.autostart:
        await sessions.start_new(session.id)
    return CreatedOut(id=session.id)


@router.get("/sessions", response_model=list[SessionOut])
def list_sessions(sessions: Sessions) -> list[SessionOut]:
    """Every session, oldest first, including those restored from storage after a restart."""
    return [SessionOut.of(record, session) for record, session in sessions.list()]


@router.get("/sessions/{session_id}", response_model=SessionOut)
def get_session(sessions: Sessions, session_id: str) -> SessionOut:
    return SessionOut.of(*sessions.record(session_id))


@router.post(
    "/sessions/{session_id}/control",
    response_model=SessionOut,
    responses={409: {}, 422: {}, 429: {}},
)
async def control_session(sessions: Sessions, session_id: str, body: ControlIn) -> SessionOut:
    """start, pause, step (one scan and move), stop (finish, keep results), reset; speed;
    teleop; go_to (drive to x, y of the map frame along a planned path), cancel_goal."""
    session = await sessions.control(
        session_id, body.action, speed=body.speed, command=body.command, x=body.x, y=body.y
    )
    return SessionOut.of(session.record(), session)


@router.delete("/sessions", response_model=DeletedOut, responses={422: {}})
async def delete_sessions(
    sessions: Sessions,
    state: Annotated[
        str | None, Query(description="finished or failed: every session in that state goes")
    ] = None,
) -> DeletedOut:
    """Delete every finished (or every failed) session with its files; active ones stay."""
    if state not in BULK_DELETE_STATES:
        given = "no state" if state is None else f"state={state!r}"
        raise ServiceError(
            422,
            f"say which sessions to delete with state=finished or state=failed (got {given}); "
            "sessions that can still run are never deleted in bulk",
        )
    return DeletedOut(deleted=list(await sessions.delete_in_state(SessionState(state))))


@router.delete("/sessions/{session_id}", status_code=204)
async def delete_session(sessions: Sessions, session_id: str) -> None:
    """Stop the session if it runs and delete it with its files."""
    await sessions.delete(session_id)


class RobotOut(BaseModel):
    connected: bool
    host: str
    port: int
    battery_v: float | None
    devices: dict[str, Any]
    hardware: str | None
    last_error: str | None
    last_stop_reason: str | None
    reconnect_count: int
    bump_count: int


@router.get("/sessions/{session_id}/robot", response_model=RobotOut, responses={409: {}})
async def robot_status(sessions: Sessions, session_id: str) -> RobotOut:
    """EV3 sessions: connection, battery voltage and detected devices (asks the brick)."""
    status = await run_in_threadpool(sessions.robot_status, session_id)
    return RobotOut(**status)


@router.get(
    f"/sessions/{{session_id}}/{THUMBNAIL_FILE}",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}, 304: {}, 404: {}},
)
async def thumbnail(sessions: Sessions, session_id: str, request: Request) -> Response:
    """A small PNG of the session's map (the longest side at most 160 px; grey unknown, white
    free, black occupied): the live map, or the last snapshot's; before the first scan, a
    simulated session's world. 404 while a replay or an EV3 session has no map yet."""
    picture = await run_in_threadpool(sessions.thumbnail, session_id)
    headers = {"ETag": picture.etag, "Cache-Control": "no-cache"}
    if request.headers.get("if-none-match") == picture.etag:
        return Response(status_code=304, headers=headers)
    return Response(picture.png, media_type="image/png", headers=headers)


@router.get("/sessions/{session_id}/{file_name}", response_class=FileResponse)
async def download(sessions: Sessions, session_id: str, file_name: str) -> FileResponse:
    """The last snapshot's map files (as the offline runner writes them) and the session's log.

    After a pause, step or stop the answer waits until that snapshot's files are in place."""
    if file_name not in DOWNLOADS:
        raise HTTPException(404, f"no download {file_name!r}; choose one of {', '.join(DOWNLOADS)}")
    _, session = sessions.record(session_id)  # 404 if unknown
    if session is not None:
        await session.map_files_ready()
    storage = sessions.storage
    if file_name == "log.jsonl":
        path = storage.session_log_path(session_id)
    else:
        folder = storage.session_map_dir(session_id)
        if file_name == QUADTREE_FILE:  # a snapshot saved while running has none: make it
            await run_in_threadpool(restore_quadtree, folder)
        path = folder / file_name
    if not path.is_file():
        raise HTTPException(
            404,
            f"{file_name} is not there yet: the map is saved when the session has stepped "
            "(every few seconds while it runs, and when it pauses or ends)",
        )
    return FileResponse(path, media_type=MEDIA_TYPES.get(file_name), filename=file_name)


@router.delete("/logs/{log_id}", status_code=204, tags=["logs"], responses={404: {}})
def delete_log(sessions: Sessions, log_id: str) -> None:
    """Delete an uploaded log; sessions that replayed it keep their own recording."""
    sessions.delete_log(log_id)


@router.post("/logs", status_code=201, response_model=CreatedOut, tags=["logs"])
async def upload_log(
    sessions: Sessions,
    log: Annotated[
        UploadFile, File(description="ev3slam .jsonl, CARMEN .log/.clf(.gz) or BreezySLAM .dat")
    ],
) -> CreatedOut:
    """Upload a recorded log; replay it with POST /api/sessions {"log_id": ...}."""
    limit = sessions.settings.max_log_bytes
    data = await log.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(413, f"the log is larger than {limit // (1024 * 1024)} MB, the limit")
    if not data:
        raise HTTPException(422, "the log file is empty")
    log_id = await run_in_threadpool(sessions.add_log, data, log.filename or "log")
    return CreatedOut(id=log_id)
