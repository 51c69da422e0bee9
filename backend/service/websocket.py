"""The WebSocket stream of a session: a snapshot on connect, then coalesced updates (protocol v1).

Each viewer has a sender (waits for the session to change, sends one frame with
everything new since its cursor, at most ``max_frames_per_s``) and a receiver
(JSON control, teleop and go-to messages). A slow viewer blocks only its own sender,
which then coalesces: there is no queue to grow. The session counts its viewers (a running
session that nobody watches pauses by itself after a while).
"""

from __future__ import annotations

import asyncio
import logging
import time
import weakref
from collections import OrderedDict

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from backend.service.dependencies import Sessions
from backend.service.errors import ServiceError
from backend.service.frames import encode_changes, encode_error, parse_client_message
from backend.service.live_view import Changes, Cursor
from backend.service.session import Session
from backend.service.session_manager import SessionManager

log = logging.getLogger(__name__)

router = APIRouter()
CLOSE_UNKNOWN_SESSION = 4404
CLOSE_NOT_LIVE = 4409
CLOSE_GONE = 4410


@router.websocket("/ws/sessions/{session_id}")
async def session_stream(websocket: WebSocket, session_id: str, sessions: Sessions) -> None:
    await websocket.accept()
    session = sessions.get(session_id)
    if session is None:
        try:
            sessions.record(session_id)
            detail = "this session was restored from storage; it has no live stream, only downloads"
            code = CLOSE_NOT_LIVE
        except ServiceError as error:
            detail, code = error.detail, CLOSE_UNKNOWN_SESSION
        await websocket.send_bytes(encode_error(detail))
        await websocket.close(code=code)
        return
    send_lock = asyncio.Lock()
    changed = session.subscribe()
    session.viewer_joined()  # counted in the session's viewers; it is not idle while watched
    sender = asyncio.create_task(_send_frames(websocket, session, changed, send_lock, sessions))
    try:
        await _receive_messages(websocket, session, sessions, send_lock)
    except WebSocketDisconnect:
        pass
    finally:
        session.viewer_left()
        session.unsubscribe(changed)
        sender.cancel()
        try:
            await sender
        except asyncio.CancelledError:
            pass
        except Exception:  # e.g. a send to a viewer that had just gone away
            log.debug("session %s: a viewer's sender ended", session_id, exc_info=True)


async def _send_frames(
    websocket: WebSocket,
    session: Session,
    changed: asyncio.Event,
    send_lock: asyncio.Lock,
    sessions: SessionManager,
) -> None:
    min_interval_s = 1.0 / sessions.settings.max_frames_per_s
    cursor = Cursor()
    while True:
        changed.clear()
        if session.closed:
            async with send_lock:
                await websocket.send_bytes(encode_error(session.closed_reason, status=410))
                await websocket.close(code=CLOSE_GONE)
            return
        changes = session.view.changes_since(cursor)
        if changes is not None:
            frame = _encoded(session, cursor, changes)
            started = time.monotonic()
            async with send_lock:
                await websocket.send_bytes(frame)
            cursor = changes.cursor
            await asyncio.sleep(max(0.0, min_interval_s - (time.monotonic() - started)))
            continue
        await changed.wait()


_FRAME_CACHE: weakref.WeakKeyDictionary[Session, OrderedDict[tuple[Cursor, Cursor], bytes]] = (
    weakref.WeakKeyDictionary()
)
FRAME_CACHE_ENTRIES = 8


def _encoded(session: Session, sent: Cursor, changes: Changes) -> bytes:
    """Viewers that keep up are at the same cursor and get the same frame: encode it once."""
    key = (sent if not changes.full else Cursor(), changes.cursor)
    cache = _FRAME_CACHE.setdefault(session, OrderedDict())
    frame = cache.get(key)
    if frame is None:
        world = session.world_placement() if changes.full else None
        frame = encode_changes(changes, session.id, world)
        cache[key] = frame
        while len(cache) > FRAME_CACHE_ENTRIES:
            cache.popitem(last=False)
    return frame


async def _receive_messages(
    websocket: WebSocket, session: Session, sessions: SessionManager, send_lock: asyncio.Lock
) -> None:
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            raise WebSocketDisconnect(message.get("code", 1000))
        text = message.get("text")
        if text is None:
            await _error(websocket, send_lock, "send JSON text messages, not binary ones")
            continue
        try:
            parsed = parse_client_message(text)
            if parsed["type"] == "control":
                await sessions.control(
                    session.id,
                    parsed["action"],
                    speed=parsed.get("speed"),
                    command=parsed.get("command"),
                    x=parsed.get("x"),
                    y=parsed.get("y"),
                )
            elif parsed["type"] == "teleop":
                await sessions.control(session.id, "teleop", command=parsed["command"])
        except ValueError as error:
            await _error(websocket, send_lock, str(error))
        except ServiceError as error:
            await _error(websocket, send_lock, error.detail, status=error.status)


async def _error(
    websocket: WebSocket, send_lock: asyncio.Lock, detail: str, status: int = 400
) -> None:
    async with send_lock:
        await websocket.send_bytes(encode_error(detail, status=status))
