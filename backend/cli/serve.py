"""Serve the dashboard and its API with uvicorn (binds 127.0.0.1 unless told otherwise)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default: 8000)")
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=Path("data"),
        help="database and saved maps (default: ./data)",
    )


def run(args: argparse.Namespace) -> int:
    import uvicorn  # imported here so that the other subcommands start without the web stack

    from backend.service.app import create_app

    app = create_app(args.data_dir)
    print(f"EV3 SLAM dashboard on http://{args.host}:{args.port}/  (data in {args.data_dir})")
    uvicorn.run(app, host=args.host, port=args.port, ws="websockets-sansio", log_level="info")
    return 0
