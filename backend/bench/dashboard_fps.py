"""How fast the dashboard draws: frames per second in headless Chromium, on the real renderer.

The page ``/?bench=1`` (frontend/src/bench.ts) feeds the dashboard's own decoder, session
model and renderer with synthetic frames — a 5 x 5 m map at 1 cm (500 x 500 cells in
64 x 64 tiles) and 1,000 particles, then the same with the service's 32-cell tiles and the
largest world (4096 x 4096 cells) — one update per animation frame (particles, scan, robot
and trajectory move; three tiles change), as a running session does, and counts the frames
drawn. Browsers draw at most once per display frame (60 Hz here), so the frame rate tops
out there; the time per draw says how much room is left. The aim is 50 frames
per second or more.

Needs the built dashboard (``frontend/dist``, ``make setup``) and Debian's Chromium.
"""

from __future__ import annotations

import json
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

AIM_FPS = 50.0
CHROMIUM = Path("/usr/bin/chromium")
VIEWPORT_PX = (1280, 800)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run"]


# (label, cells per map side, cells per tile side); the first is the case the aim is set for
CASES = [
    ("5 x 5 m at 1 cm, 64-cell tiles (the aim's case)", 500, 64),
    ("5 x 5 m at 1 cm, 32-cell tiles (the service's tiles)", 500, 32),
    ("41 x 41 m at 1 cm, 32-cell tiles (the largest world, 4096 px)", 4096, 32),
]


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section ``## Dashboard``."""
    runs = 3 if quick else 5
    seconds = 2.0 if quick else 4.0
    header = [
        "## Dashboard",
        "",
        "Frames drawn per second by the dashboard's renderer in headless Chromium "
        f"(`{CHROMIUM}`, software rendering, {VIEWPORT_PX[0]} x {VIEWPORT_PX[1]} CSS px "
        "at 1 device pixel per CSS pixel), fed one synthetic update per animation frame "
        "through the real decoder and session model (`/?bench=1`, frontend/src/bench.ts): "
        "1,000 particles, a 36-beam scan, the robot and trajectory moving, three changed "
        "tiles per update, the whole map in view. The first row is the case the aim is set for "
        "(500 x 500 cells in 64 x 64 tiles); the others show the service's tile size and the "
        f"largest world. Median of {runs} runs of {seconds:g} s each. Aim: {AIM_FPS:.0f} "
        "frames/s; a browser draws at most once per display frame (60 Hz), so the draw time "
        "says how much room is left. The snapshot columns: decoding and taking in the first "
        "frame with every tile, and painting all of its bitmaps (a few milliseconds per "
        "animation frame, so the page never stalls).",
        "",
    ]
    try:
        measured = [(label, _measure(runs, seconds, cells, tile)) for label, cells, tile in CASES]
    except _UnavailableError as error:
        return "\n".join([*header, f"Not measured: {error}.", ""])
    lines = [
        *header,
        "| map | tiles | frames/s | ratio to the 50/s aim | draw, median "
        "| draw, 95th pct. | snapshot size | snapshot taken in | snapshot painted in |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, results in measured:
        fps = statistics.median(r["fps"] for r in results)

        def median(name: str, results: list[dict[str, Any]] = results) -> float:
            return float(statistics.median(r[name] for r in results))

        lines.append(
            f"| {label} | {results[0]['tiles']:,} | {fps:.1f} | {fps / AIM_FPS:.2f} "
            f"| {median('drawMsMedian'):.1f} ms | {median('drawMsP95'):.1f} ms "
            f"| {results[0]['snapshotBytes'] / 1e6:.1f} MB | {median('snapshotApplyMs'):.0f} ms "
            f"| {median('snapshotPaintMs'):.0f} ms |"
        )
    lines += [
        "",
        "Frames/s per run, first row: "
        + ", ".join(f"{r['fps']:.1f}" for r in measured[0][1])
        + ".",
        "",
    ]
    return "\n".join(lines)


class _UnavailableError(RuntimeError):
    """The benchmark cannot run here (no browser, no build, no Playwright)."""


def _measure(runs: int, seconds: float, cells: int, tile: int) -> list[dict[str, Any]]:
    from backend.service.app import FRONTEND_DIST

    if not (FRONTEND_DIST / "index.html").is_file():
        raise _UnavailableError(f"the dashboard is not built ({FRONTEND_DIST}); run `make setup`")
    if not CHROMIUM.is_file():
        raise _UnavailableError(f"{CHROMIUM} is missing (`make setup` installs it)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise _UnavailableError("Playwright for Python is not installed") from None

    with (
        tempfile.TemporaryDirectory() as data_dir,
        _Server(Path(data_dir)) as url,
        sync_playwright() as playwright,
    ):
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        try:
            results = []
            for _ in range(runs):
                page = browser.new_page(
                    viewport={"width": VIEWPORT_PX[0], "height": VIEWPORT_PX[1]},
                    device_scale_factor=1,
                )
                page.goto(
                    f"{url}/?bench=1&seconds={seconds}&particles=1000&cells={cells}&tile={tile}"
                )
                page.wait_for_function(
                    "() => window.__ev3slamBench !== undefined", timeout=(seconds + 30) * 1000
                )
                results.append(json.loads(page.evaluate("JSON.stringify(window.__ev3slamBench)")))
                page.close()
            return results
        finally:
            browser.close()


class _Server:
    """The service (serving frontend/dist) under uvicorn in a thread, on a free port."""

    def __init__(self, data_dir: Path) -> None:
        import uvicorn

        from backend.service.app import create_app

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind(("127.0.0.1", 0))
        host, port = self._sock.getsockname()
        self.url = f"http://{host}:{port}"
        config = uvicorn.Config(
            create_app(data_dir), host=host, port=port, ws="websockets-sansio", log_level="warning"
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [self._sock]}, daemon=True
        )

    def __enter__(self) -> str:
        self._thread.start()
        deadline = time.monotonic() + 15
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise _UnavailableError("the service did not start")
            time.sleep(0.05)
        return self.url

    def __exit__(self, *_: object) -> None:
        self._server.should_exit = True
        self._thread.join(10)
        self._sock.close()


if __name__ == "__main__":
    print(run(quick=True))
