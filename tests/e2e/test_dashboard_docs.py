"""/docs in a real browser that cannot reach the internet: Swagger UI renders the API from the
server's own files (frontend/dist/docs-assets, copied from npm swagger-ui-dist by the build),
and no request leaves the server's origin."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import pytest
from playwright.sync_api import Page, Request, Response, Route

from backend.service.access import LOOPBACK_NAMES

if TYPE_CHECKING:
    from tests.e2e.conftest import LiveServer

pytestmark = pytest.mark.e2e


def origin(url: str) -> str:
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}"


def test_docs_render_the_api_with_no_request_beyond_the_server(
    page: Page,
    live_server: LiveServer,
    page_errors: list[str],
    screenshot: Callable[[str], Path],
) -> None:
    requested: list[str] = []
    failed: list[str] = []
    blocked: list[str] = []

    def only_loopback(route: Route) -> None:
        """The test's own offline switch: whatever is not loopback never leaves the browser."""
        if urlsplit(route.request.url).hostname in LOOPBACK_NAMES:
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort("internetdisconnected")

    def on_response(response: Response) -> None:
        if response.status >= 400:
            failed.append(f"{response.status} {response.url}")

    def on_failed(request: Request) -> None:
        failed.append(f"{request.failure} {request.url}")

    page.route("**/*", only_loopback)
    page.on("request", lambda request: requested.append(request.url))
    page.on("response", on_response)
    page.on("requestfailed", on_failed)
    page.context.clear_cookies()  # no token: /docs and its files are open like the dashboard's

    page.goto("/docs")
    page.locator(".swagger-ui .info .title", has_text="EV3 SLAM").wait_for()
    health = page.locator(".opblock-summary-path", has_text="/api/health")
    health.first.wait_for()
    page.wait_for_load_state("networkidle")
    screenshot("docs")

    assert requested, "the browser recorded no request at all"
    network = [url for url in requested if not url.startswith(("data:", "blob:"))]
    assert all(origin(url) == live_server.url for url in network), network
    paths = {urlsplit(url).path for url in network}
    assert {
        "/docs",
        "/docs-assets/swagger-ui-bundle.js",
        "/docs-assets/swagger-ui.css",
        "/openapi.json",
    } <= paths
    assert blocked == []
    assert failed == []
    assert page_errors == []
    # The stylesheet applied (a page without it still shows the text, unstyled).
    weight = page.locator(".opblock-summary-method").first.evaluate(
        "(element) => getComputedStyle(element).fontWeight"
    )
    assert int(weight) >= 600
