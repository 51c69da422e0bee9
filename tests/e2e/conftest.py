"""Fixtures for the end-to-end tests: a real server and Debian's Chromium driven by Playwright.

- ``live_server`` (session): the FastAPI app under uvicorn in a thread, on a free port, serving
  the built ``frontend/dist``; its data directory is a temporary folder.
- ``browser`` (session): headless Chromium from ``/usr/bin/chromium`` (``make setup`` installs
  it; Playwright's own browser download needs the internet).
- ``page`` (per test): a fresh browser context whose relative URLs go to the live server; it
  records console errors and uncaught page errors in ``page_errors``.
- ``screenshot``: saves PNGs under ``test-output/e2e/`` at the repository root.
- ``dashboard`` (per test): the page opened at ``/`` with the world gallery loaded, wrapped
  in :class:`Dashboard` (settings, the debug hook ``window.__ev3slam``, canvas pixel counts).
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import uvicorn
from playwright.sync_api import (
    Browser,
    BrowserContext,
    ConsoleMessage,
    Error,
    Page,
    ViewportSize,
    sync_playwright,
)
from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

from backend.service.access import TOKEN_COOKIE, AccessPolicy, new_token
from backend.service.app import FRONTEND_DIST, create_app
from backend.service.config import ServiceSettings

REPO_ROOT = Path(__file__).resolve().parents[2]
OUTPUT_DIR = REPO_ROOT / "test-output" / "e2e"
CHROMIUM = Path("/usr/bin/chromium")

# The machine has no internet: keep Chromium from phoning home (updates, sync, pings), which
# would only slow it down. Playwright 1.65 passes most of these itself; they are listed so that
# the tests do not depend on its defaults. --no-sandbox: the tests run as root in a container.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-default-apps",
    "--disable-domain-reliability",
    "--disable-sync",
    "--metrics-recording-only",
    "--no-first-run",
    "--no-default-browser-check",
    "--no-pings",
]
VIEWPORT: ViewportSize = {"width": 1280, "height": 800}
SERVER_START_TIMEOUT_S = 15.0


@dataclass(frozen=True)
class LiveServer:
    url: str
    data_dir: Path
    token: str  # the server signs in as `serve` does: pages get the cookie its link sets


def _bind_free_port() -> socket.socket:
    """A listening-ready socket on 127.0.0.1 and a free port, handed to uvicorn (no race)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    return sock


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    if not (FRONTEND_DIST / "index.html").is_file():
        pytest.fail(
            f"{FRONTEND_DIST / 'index.html'} is missing: the dashboard is not built. "
            "Run `make setup` (or `cd frontend && npm ci && npm run build`).",
            pytrace=False,
        )
    data_dir = tmp_path_factory.mktemp("e2e-data")
    sock = _bind_free_port()
    host, port = sock.getsockname()
    token = new_token()
    config = uvicorn.Config(
        create_app(
            data_dir,
            # as `serve` runs them: simulated and replayed sessions in worker processes
            settings=ServiceSettings(session_processes=True),
            access=AccessPolicy.for_bind(host, token),
        ),
        host=host,
        port=port,
        ws="websockets-sansio",
        log_level="warning",
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(
        target=server.run, kwargs={"sockets": [sock]}, name="e2e-uvicorn", daemon=True
    )
    thread.start()
    try:
        thread.join(0.05)
        waited = 0.05
        while not server.started:
            if not thread.is_alive():
                pytest.fail("the e2e server stopped while starting; see the log above")
            if waited > SERVER_START_TIMEOUT_S:
                pytest.fail(f"the e2e server did not start within {SERVER_START_TIMEOUT_S} s")
            thread.join(0.05)
            waited += 0.05
        yield LiveServer(url=f"http://{host}:{port}", data_dir=data_dir, token=token)
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    if not CHROMIUM.is_file():
        pytest.fail(
            f"{CHROMIUM} is missing: the browser tests drive Debian's Chromium. "
            "Run `make setup`, which installs it (apt-get install chromium).",
            pytrace=False,
        )
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def page_errors() -> list[str]:
    """Console errors and uncaught exceptions of the test's page; tests may assert it is empty."""
    return []


def sign_in(context: BrowserContext, server: LiveServer) -> None:
    """The cookie that opening the server's sign-in link sets (test_dashboard_sign_in opens
    the link itself)."""
    context.add_cookies(
        [
            {
                "name": TOKEN_COOKIE,
                "value": server.token,
                "url": server.url,
                "httpOnly": True,
                "sameSite": "Strict",
            }
        ]
    )


@pytest.fixture
def page(browser: Browser, live_server: LiveServer, page_errors: list[str]) -> Iterator[Page]:
    context = browser.new_context(base_url=live_server.url, viewport=VIEWPORT)
    context.set_default_timeout(10_000)
    sign_in(context, live_server)
    page = context.new_page()

    def on_console(message: ConsoleMessage) -> None:
        if message.type == "error":
            page_errors.append(f"console: {message.text}")

    def on_page_error(error: Error) -> None:
        page_errors.append(f"page error: {error.message}")

    page.on("console", on_console)
    page.on("pageerror", on_page_error)
    try:
        yield page
    finally:
        context.close()


@pytest.fixture
def screenshot(page: Page, request: pytest.FixtureRequest) -> Callable[[str], Path]:
    """``screenshot("name")`` saves the page as test-output/e2e/<test>-<name>.png."""

    def take(name: str) -> Path:
        OUTPUT_DIR.mkdir(parents=True, exist_ok=True)
        test_name = request.node.name.replace("/", "_").replace("[", "-").rstrip("]")
        path = OUTPUT_DIR / f"{test_name}-{name}.png"
        page.screenshot(path=path, full_page=True)
        return path

    return take


# ------------------------------------------------------------------ the dashboard's hooks


class Dashboard:
    """The dashboard page as the tests drive it: its stable test ids and its debug hook.

    ``window.__ev3slam`` (frontend/src/main.ts) is read-only apart from ``dropConnection()``.
    """

    def __init__(self, page: Page) -> None:
        self.page = page

    def open(self) -> Dashboard:
        self.page.goto("/")
        self.page.wait_for_function("() => window.__ev3slam !== undefined")
        self.page.locator('[data-testid="world-gallery"] .world-card').first.wait_for()
        return self

    def hook(self, name: str) -> object:
        return self.page.evaluate(f"() => window.__ev3slam.{name}")

    def select_world(self, world_id: str) -> None:
        self.page.locator(f'[data-testid="world-gallery"] [data-world="{world_id}"]').click()

    def configure(
        self,
        policy: str | None = "wall-follow",
        max_steps: int = 200,
        speed: str = "0",
        particles: int = 50,
    ) -> None:
        """The Run panel's settings; ``policy=None`` keeps the page's default."""
        if policy is not None:
            self.page.select_option("#policy", policy)
        self.page.fill("#max-steps", str(max_steps))
        self.page.fill("#particles", str(particles))
        self.page.select_option("#speed", speed)

    def wait_for(self, expression: str, timeout_ms: float = 15_000) -> None:
        """Wait until a JavaScript expression over ``h`` (the debug hook) is true; on a timeout
        the error shows what the hook said, and the page's session error if any."""
        try:
            self.page.wait_for_function(
                f"() => {{ const h = window.__ev3slam; return Boolean({expression}); }}",
                timeout=timeout_ms,
            )
        except PlaywrightTimeoutError as error:
            seen = self.page.evaluate(
                "() => { const h = window.__ev3slam; return {state: h.state, step: h.step,"
                " sessionId: h.sessionId, framesReceived: h.framesReceived,"
                " sessionError: document.querySelector('[data-testid=session-error]')"
                "?.textContent} }"
            )
            raise AssertionError(f"never true: {expression}; the hook says {seen}") from error

    def canvas_pixels(self, kind: str = "dark") -> int:
        """Map canvas pixels of one colour, outside the scale bar in the lower-left corner.

        ``dark``: nearly black, the occupied cells (walls) of the map; ``world``: the slate
        blue of the true world's walls; ``odometry``: the teal of the dead-reckoning path.
        """
        return int(
            self.page.evaluate(
                """(kind) => {
                const canvas = document.querySelector('[data-testid="map-canvas"]');
                const ratio = canvas.width / canvas.clientWidth;
                const data = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
                const barRight = 260 * ratio, barTop = canvas.height - 60 * ratio;
                let count = 0;
                for (let i = 0; i < data.length; i += 4) {
                  const p = i / 4, x = p % canvas.width, y = Math.floor(p / canvas.width);
                  if (x < barRight && y > barTop) continue;
                  const [r, g, b] = [data[i], data[i + 1], data[i + 2]];
                  const hit = kind === 'dark' ? r < 50 && g < 50 && b < 50
                    : kind === 'odometry' ? r < 40 && g > 100 && g < 135 && b > 125 && b < 165
                    : b > 120 && r < 80 && g < 100;
                  if (hit) count += 1;
                }
                return count;
            }""",
                kind,
            )
        )


@pytest.fixture
def dashboard(page: Page) -> Dashboard:
    return Dashboard(page).open()
