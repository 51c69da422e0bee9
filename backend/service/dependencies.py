"""What routes are given (FastAPI ``Depends``): the app's session manager, worlds and settings.

``create_app`` builds them once and keeps them on ``app.state``; a route names the one it
needs by type (``sessions: Sessions``) instead of reaching into the app.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from backend.service.config import ServiceSettings
from backend.service.session_manager import SessionManager
from backend.service.worlds import WorldCatalogue


def session_manager(connection: HTTPConnection) -> SessionManager:
    manager: SessionManager = connection.app.state.sessions
    return manager


def world_catalogue(connection: HTTPConnection) -> WorldCatalogue:
    catalogue: WorldCatalogue = connection.app.state.worlds
    return catalogue


def service_settings(connection: HTTPConnection) -> ServiceSettings:
    settings: ServiceSettings = connection.app.state.settings
    return settings


Sessions = Annotated[SessionManager, Depends(session_manager)]
Worlds = Annotated[WorldCatalogue, Depends(world_catalogue)]
Settings = Annotated[ServiceSettings, Depends(service_settings)]
