"""Serve the dashboard and its API with uvicorn (binds 127.0.0.1 unless told otherwise)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from backend.service.access import AccessPolicy, check_token, is_loopback, load_or_create_token
from backend.service.config import ServiceSettings
from backend.service.storage import StorageQuota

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
    quota = DEFAULTS.storage_quota
    for flag, default, what in (
        ("--max-stored-worlds", quota.max_worlds, "uploaded worlds kept"),
        ("--max-stored-logs", quota.max_logs, "uploaded logs kept"),
        ("--max-stored-sessions", quota.max_sessions, "sessions kept, in every state"),
    ):
        parser.add_argument(
            flag,
            type=int,
            default=default,
            help=f"{what}; one more answers 507 (default: {default})",
        )
    parser.add_argument(
        "--max-data-gb",
        type=float,
        default=quota.max_data_bytes / 1024**3,
        help="gigabytes the data directory may hold; an upload or session beyond answers 507 "
        f"(default: {quota.max_data_bytes / 1024**3:g})",
    )
    parser.add_argument(
        "--idle-pause-s",
        type=float,
        default=DEFAULTS.idle_pause_s,
        metavar="SECONDS",
        help="a running session that no browser has watched for this long pauses by itself "
        f"(an EV3's motors stop); 0: never (default: {DEFAULTS.idle_pause_s:g})",
    )
    parser.add_argument(
        "--session-threads",
        action="store_true",
        help="run simulated and replayed sessions in threads of the server instead of a "
        "worker process each (which uses every core; EV3 and teleop sessions run in the "
        "server either way)",
    )
    parser.add_argument(
        "--token",
        help="the token that signs in (at least 16 characters; default: the one kept in "
        "DATA_DIR/token, made on first start)",
    )
    parser.add_argument(
        "--no-auth",
        action="store_true",
        help="no token at all: allowed only when binding a loopback address",
    )
    parser.add_argument(
        "--allowed-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name the server answers to besides the bound one and localhost, e.g. "
        "the machine's name on the network (repeat for more)",
    )
    parser.add_argument(
        "--ev3-networks",
        action="append",
        metavar="CIDR,...",
        help="the networks EV3 sessions may connect into; every address a session's host "
        "resolves to must lie in one (comma-separated or repeated; default: "
        f"{','.join(DEFAULTS.ev3_networks)}: loopback, link-local and private ranges)",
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


def ev3_networks(values: list[str] | None) -> tuple[str, ...]:
    """The CIDRs of ``--ev3-networks`` (each comma-separated), or the default without it."""
    if values is None:
        return DEFAULTS.ev3_networks
    return tuple(part.strip() for value in values for part in value.split(",") if part.strip())


def access_policy(args: argparse.Namespace) -> AccessPolicy:
    """The token and host names from the flags; ValueError for a combination not allowed."""
    if args.no_auth:
        if args.token is not None:
            raise ValueError("--no-auth and --token contradict each other; pass one")
        if not is_loopback(args.host):
            raise ValueError(
                f"--no-auth is allowed only on a loopback address, not {args.host}: anyone on "
                "the network could drive the robot"
            )
        token = None
    elif args.token is not None:
        check_token(args.token, "--token")
        token = args.token
    else:
        token = load_or_create_token(args.data_dir)
    return AccessPolicy.for_bind(args.host, token, args.allowed_host)


def run(args: argparse.Namespace) -> int:
    import uvicorn  # imported here so that the other subcommands start without the web stack

    from backend.service.app import create_app
    from backend.service.ws_protocol import FastDeflateProtocol

    try:
        settings = ServiceSettings(
            max_running_sessions=args.max_sessions,
            max_particles=args.max_particles,
            max_steps=args.max_steps,
            storage_quota=StorageQuota(
                max_worlds=args.max_stored_worlds,
                max_logs=args.max_stored_logs,
                max_sessions=args.max_stored_sessions,
                max_data_bytes=int(args.max_data_gb * 1024**3),
            ),
            ev3_networks=ev3_networks(args.ev3_networks),
            idle_pause_s=args.idle_pause_s,
            session_processes=not args.session_threads,
        )
    except ValueError as error:
        print(f"error: {error}")
        return 2
    try:
        access = access_policy(args)
    except ValueError as error:
        print(f"error: {error}")
        return 2
    configure_logging(args.log_level)
    app = create_app(args.data_dir, settings=settings, access=access)
    shown_host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    sign_in = f"?token={access.token}" if access.token is not None else ""
    print(
        f"EV3 SLAM dashboard on http://{shown_host}:{args.port}/{sign_in}  (data in {args.data_dir})"
    )
    if not is_loopback(args.host):
        print(
            f"warning: bound to {args.host}: anyone who can reach this machine on port "
            f"{args.port} and has the token can drive a connected robot, upload files and "
            "delete sessions; the token travels unencrypted (put a TLS proxy in front on an "
            "untrusted network). Host names answered: "
            + ", ".join(sorted({*access.hosts, "localhost", "127.0.0.1"}))
        )
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        ws=FastDeflateProtocol,
        log_level=args.log_level,
        log_config=None,
    )
    return 0
