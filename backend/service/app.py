"""The FastAPI application: REST under /api, the built dashboard at /."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

import backend

FRONTEND_DIST = Path(__file__).resolve().parents[2] / "frontend" / "dist"

_NOT_BUILT_PAGE = """<!doctype html><title>EV3 SLAM</title>
<p>The dashboard has not been built. Run <code>make run</code>, which builds it into
<code>frontend/dist</code> and serves it here.</p>"""


def create_app(data_dir: Path, frontend_dist: Path = FRONTEND_DIST) -> FastAPI:
    """Build the app; ``data_dir`` holds the database and saved maps."""
    data_dir.mkdir(parents=True, exist_ok=True)
    app = FastAPI(title="EV3 SLAM", version=backend.__version__)
    app.state.data_dir = data_dir

    @app.get("/api/health")
    def health() -> dict[str, str]:
        """Liveness check for load balancers and the dashboard's connection indicator."""
        return {"status": "ok", "version": backend.__version__}

    if (frontend_dist / "index.html").is_file():
        app.mount("/", StaticFiles(directory=frontend_dist, html=True), name="frontend")
    else:

        @app.get("/", response_class=HTMLResponse)
        def not_built() -> str:
            return _NOT_BUILT_PAGE

    return app
