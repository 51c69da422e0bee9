"""Serve the dashboard and its API with uvicorn (binds 127.0.0.1 unless told otherwise)."""

from __future__ import annotations

import argparse
from pathlib import Path

from backend.service.config import ServiceSettings

DEFAULTS = ServiceSettings()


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
    app = create_app(args.data_dir, settings=settings)
    print(f"EV3 SLAM dashboard on http://{args.host}:{args.port}/  (data in {args.data_dir})")
    uvicorn.run(app, host=args.host, port=args.port, ws="websockets-sansio", log_level="info")
    return 0
