"""The service's limits and timings in one frozen object, so tests and the CLI can change them."""

from __future__ import annotations

from dataclasses import dataclass

from backend.sim.world import MAX_IMAGE_BYTES, MAX_IMAGE_SIDE_PX, MAX_YAML_BYTES


@dataclass(frozen=True)
class ServiceSettings:
    """Bounds that protect the machine (sessions, particles, steps, upload sizes) and the
    snapshot and frame rates."""

    max_running_sessions: int = 8  # beyond this, starting one more answers 429
    max_live_sessions: int = 32  # ended sessions beyond this are dropped from memory (kept on disk)
    max_particles: int = 2000  # a session asking for more answers 422
    max_steps: int = 100_000  # a session's step limit may not exceed this (422)
    snapshot_interval_s: float = 5.0  # map exports written at least this often while running
    max_frames_per_s: float = 30.0  # WebSocket update frames per viewer
    max_image_bytes: int = MAX_IMAGE_BYTES
    max_image_side_px: int = MAX_IMAGE_SIDE_PX
    max_yaml_bytes: int = MAX_YAML_BYTES
    max_log_bytes: int = 200 * 1024 * 1024  # uploaded logs for replay

    def __post_init__(self) -> None:
        if (
            self.max_running_sessions < 1
            or self.max_live_sessions < 1
            or self.max_particles < 1
            or self.max_steps < 1
        ):
            raise ValueError("session limits must be at least 1")
        if self.snapshot_interval_s <= 0 or self.max_frames_per_s <= 0:
            raise ValueError("snapshot interval and frame rate must be positive")
