"""The FastAPI application: REST under /api, WebSocket streams under /ws, the dashboard at /."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

import backend
from backend.service.access import AccessGuard, AccessPolicy
from backend.service.body_limits import BodyLimit, BodyLimits
from backend.service.config import ServiceSettings
from backend.service.errors import ServiceError
from backend.service.routes_history import router as history_router
from backend.service.routes_sessions import router as sessions_router
from backend.service.routes_worlds import router as worlds_router
from backend.service.session_manager import SessionManager
from backend.service.storage import Storage
from backend.service.websocket import router as websocket_router
from backend.service.worlds import WorldCatalogue
from backend.sim.world import BUNDLED_WORLDS_DIR

FRONTEND_DIST = Path(__file__).resolve().parents[2] / "frontend" / "dist"
# Swagger UI's files (npm swagger-ui-dist), which frontend/build.mjs copies into the build:
# /docs loads them from here rather than from a CDN, so that it works offline.
DOCS_ASSETS = "docs-assets"
SWAGGER_JS, SWAGGER_CSS, SWAGGER_FAVICON = (
    "swagger-ui-bundle.js",
    "swagger-ui.css",
    "favicon-32x32.png",
)

_NOT_BUILT_PAGE = """<!doctype html><title>EV3 SLAM</title>
<p>The dashboard has not been built. Run <code>make run</code>, which builds it into
<code>frontend/dist</code> and serves it here.</p>"""

_DOCS_NOT_BUILT_PAGE = """<!doctype html><title>EV3 SLAM API</title>
<p>The interactive API docs come with the dashboard's build, which is missing. Run
<code>make run</code>, which builds it into <code>frontend/dist</code> (Swagger UI's files in
<code>frontend/dist/docs-assets</code>) and serves the docs here. Meanwhile the API's
OpenAPI schema is at <a href="/openapi.json">/openapi.json</a>.</p>"""


def create_app(
    data_dir: Path,
    frontend_dist: Path = FRONTEND_DIST,
    settings: ServiceSettings | None = None,
    bundled_worlds: Path = BUNDLED_WORLDS_DIR,
    access: AccessPolicy | None = None,
) -> FastAPI:
    """Build the app; ``data_dir`` holds the database, uploaded worlds, logs and saved maps.

    ``access`` guards it (``backend.service.access``); by default it answers loopback host
    names only and same-origin writes, with no token: ``serve`` adds the token."""
    settings = settings if settings is not None else ServiceSettings()
    storage = Storage(data_dir, settings.storage_quota)
    worlds = WorldCatalogue(storage, bundled_worlds)
    manager = SessionManager(storage, worlds, settings)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        yield
        await manager.shutdown()  # pause running sessions and write their final snapshots

    # /docs is served below from local files; ReDoc is off (it would need a CDN too).
    app = FastAPI(
        title="EV3 SLAM",
        version=backend.__version__,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
    )
    app.state.data_dir = data_dir
    app.state.settings = settings
    app.state.storage = storage
    app.state.worlds = worlds
    app.state.sessions = manager

    upload_limits = {
        "/api/worlds": BodyLimit(
            settings.max_image_bytes + settings.max_yaml_bytes,
            "scale the image down or save it as a black-and-white PNG",
        ),
        "/api/logs": BodyLimit(settings.max_log_bytes, "replay a shorter part of the log"),
    }
    app.add_middleware(BodyLimits, limits=upload_limits)

    @app.exception_handler(ServiceError)
    async def service_error(_: Request, error: ServiceError) -> JSONResponse:
        """What the manager, a session or the world catalogue refused, with its status."""
        return JSONResponse({"detail": error.detail}, status_code=error.status)

    @app.exception_handler(RequestValidationError)
    async def validation_error(_: Request, error: RequestValidationError) -> JSONResponse:
        """One readable sentence instead of pydantic's list, like every other 4xx here."""
        problems = []
        for item in error.errors():
            where = ".".join(str(part) for part in item.get("loc", ()) if part != "body")
            problems.append(f"{where or 'request'}: {item.get('msg', 'invalid')}")
        return JSONResponse({"detail": "; ".join(problems)}, status_code=422)

    @app.get("/api/health")
    async def health() -> dict[str, str]:
        """Liveness check for load balancers and the dashboard's connection indicator; on the
        event loop itself, not a worker thread: no hop through a busy thread pool."""
        return {"status": "ok", "version": backend.__version__}

    app.include_router(worlds_router)
    app.include_router(history_router)  # before the sessions' /sessions/{id}/{file_name}
    app.include_router(sessions_router)
    app.include_router(websocket_router)

    docs_assets = frontend_dist / DOCS_ASSETS
    docs_built = all((docs_assets / name).is_file() for name in (SWAGGER_JS, SWAGGER_CSS))

    @app.get("/docs", include_in_schema=False, response_class=HTMLResponse)
    def docs(request: Request) -> HTMLResponse:
        """Swagger UI, every file from this server: its page loads nothing from elsewhere."""
        if not docs_built:
            return HTMLResponse(_DOCS_NOT_BUILT_PAGE)
        root = request.scope.get("root_path", "").rstrip("/")
        return get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}",
            title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{root}/{DOCS_ASSETS}/{SWAGGER_JS}",
            swagger_css_url=f"{root}/{DOCS_ASSETS}/{SWAGGER_CSS}",
            swagger_favicon_url=f"{root}/{DOCS_ASSETS}/{SWAGGER_FAVICON}",
            # null: no badge that sends the schema to validator.swagger.io
            swagger_ui_parameters={"validatorUrl": None},
        )

    if docs_built:  # also when the dashboard itself is not built
        app.mount(f"/{DOCS_ASSETS}", StaticFiles(directory=docs_assets), name=DOCS_ASSETS)

    # Outermost: nothing else runs for a request the guard refuses.
    app.add_middleware(AccessGuard, policy=access if access is not None else AccessPolicy())

    # Last, so that /api and /ws routes win over the static files.
    if (frontend_dist / "index.html").is_file():
        app.mount("/", StaticFiles(directory=frontend_dist, html=True), name="frontend")
    else:

        @app.get("/", response_class=HTMLResponse)
        def not_built() -> str:
            return _NOT_BUILT_PAGE

    return app
