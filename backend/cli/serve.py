"""Serve the dashboard and its API with uvicorn (binds 127.0.0.1 unless told otherwise)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from backend.service.config import ServiceSettings

DEFAULTS = ServiceSettings()
LOG_LEVELS = ("debug", "info", "warning", "error")
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default: 8000)")
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=Path("data"),
        help="database and saved maps (default: ./data)",
    )
    parser.add_argument(
        "--max-sessions",
        type=int,
        default=DEFAULTS.max_running_sessions,
        help=f"sessions running at once; one more answers 429 (default: {DEFAULTS.max_running_sessions})",
    )
    parser.add_argument(
        "--max-particles",
        type=int,
        default=DEFAULTS.max_particles,
        help=f"largest particle count a session may ask for (default: {DEFAULTS.max_particles})",
    )
    parser.add_argument(
        "--max-steps",
        type=int,
        default=DEFAULTS.max_steps,
        help=f"largest step limit a session may ask for (default: {DEFAULTS.max_steps})",
    )
    parser.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        default="info",
        help="the least severe log records shown, the server's and uvicorn's (default: info)",
    )


def configure_logging(level: str) -> None:
    """One line per record on stderr, for the service and uvicorn alike: uvicorn is started
    without a logging configuration of its own, so its loggers propagate to this one."""
    logging.basicConfig(level=level.upper(), format=LOG_FORMAT)


def run(args: argparse.Namespace) -> int:
    import uvicorn  # imported here so that the other subcommands start without the web stack

    from backend.service.app import create_app

    try:
        settings = ServiceSettings(
            max_running_sessions=args.max_sessions,
            max_particles=args.max_particles,
            max_steps=args.max_steps,
        )
    except ValueError as error:
        print(f"error: {error}")
        return 2
    configure_logging(args.log_level)
    app = create_app(args.data_dir, settings=settings)
    print(f"EV3 SLAM dashboard on http://{args.host}:{args.port}/  (data in {args.data_dir})")
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        ws="websockets-sansio",
        log_level=args.log_level,
        log_config=None,
    )
    return 0
