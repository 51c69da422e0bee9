"""The service's limits and timings in one frozen object, so tests and the CLI can change them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from backend.service.robot_targets import DEFAULT_EV3_NETWORKS, parse_networks
from backend.service.storage import StorageQuota
from backend.sim.world import MAX_IMAGE_BYTES, MAX_IMAGE_SIDE_PX, MAX_YAML_BYTES


@dataclass(frozen=True)
class ServiceSettings:
    """Bounds that protect the machine (sessions, particles, steps, upload sizes), the
    snapshot and frame rates, and where EV3 sessions may connect (docs/security.md)."""

    max_running_sessions: int = 8  # beyond this, starting one more answers 429
    max_live_sessions: int = 32  # ended sessions beyond this are dropped from memory (kept on disk)
    # Sessions not ended (created, running, paused, disconnected) hold a log file, a robot or
    # a simulator each: creating one more answers 429.
    max_open_sessions: int = 64
    max_particles: int = 2000  # a session asking for more answers 422
    max_steps: int = 100_000  # a session's step limit may not exceed this (422)
    snapshot_interval_s: float = 5.0  # map exports written at least this often while running
    max_frames_per_s: float = 30.0  # WebSocket update frames per viewer
    max_image_bytes: int = MAX_IMAGE_BYTES
    max_image_side_px: int = MAX_IMAGE_SIDE_PX
    max_yaml_bytes: int = MAX_YAML_BYTES
    max_log_bytes: int = 200 * 1024 * 1024  # uploaded logs for replay
    storage_quota: StorageQuota = field(default_factory=StorageQuota)  # what is kept on disk
    ev3_networks: tuple[str, ...] = DEFAULT_EV3_NETWORKS  # CIDRs EV3 sessions may connect into
    ev3_connect_timeout_s: float = 5.0  # an agent's answer; every failed connect takes this long
    # A running session that no WebSocket viewer has watched for this long (since it started
    # or its last viewer left) pauses by itself, an EV3's motors stopped; 0: never.
    idle_pause_s: float = 600.0
    # Simulated and replayed sessions run in a worker process each (``session_worker``), so
    # that sessions use every core; False: in threads of the server (``serve`` turns it on).
    session_processes: bool = False

    def __post_init__(self) -> None:
        if (
            self.max_running_sessions < 1
            or self.max_live_sessions < 1
            or self.max_open_sessions < 1
            or self.max_particles < 1
            or self.max_steps < 1
        ):
            raise ValueError("session limits must be at least 1")
        if self.snapshot_interval_s <= 0 or self.max_frames_per_s <= 0:
            raise ValueError("snapshot interval and frame rate must be positive")
        object.__setattr__(self, "ev3_networks", tuple(self.ev3_networks))  # a list, hashable
        parse_networks(self.ev3_networks)  # ValueError naming --ev3-networks
        if not self.ev3_connect_timeout_s > 0:
            raise ValueError("the EV3 connect timeout must be positive")
        if not (math.isfinite(self.idle_pause_s) and self.idle_pause_s >= 0):
            raise ValueError(
                "the idle pause (--idle-pause-s) is a number of seconds >= 0 (0: never pause)"
            )
