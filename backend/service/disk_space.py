"""A full disk, said in words and survived: uploads answer 507 and leave nothing behind, and
a reserve kept in the data directory gives back room for deletes and final snapshots.

Without the reserve a full disk locks itself: SQLite needs a few pages to record a
DELETE, and a session's last snapshot needs room for its files, so the space could
not be freed through the API that would free it. The reserve is one file of
``RESERVE_BYTES`` made at start; the first write that finds the disk full releases it
(:meth:`DiskReserve.release`), and it is made again once there is room
(:meth:`DiskReserve.restore`, after a delete).
"""

from __future__ import annotations

import errno
import logging
import os
import threading
from pathlib import Path

from backend.service.errors import ServiceError

log = logging.getLogger(__name__)

RESERVE_FILE = ".disk-reserve"
RESERVE_BYTES = 8 * 1024 * 1024
_FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT}


def is_disk_full(error: BaseException) -> bool:
    """Whether an error is the disk (or the user's quota) being full, from a write or SQLite."""
    if isinstance(error, OSError) and error.errno in _FULL_ERRNOS:
        return True
    return "database or disk is full" in str(error)


class DiskFullError(ServiceError):
    """507 Insufficient Storage: the disk under the data directory is full."""

    def __init__(self, what: str) -> None:
        super().__init__(
            507,
            f"the disk under the server's data directory is full, so {what}; delete sessions, "
            "logs or worlds (DELETE /api/sessions/ID, /api/logs/ID, /api/worlds/ID) or free "
            "space on that disk",
        )


class DiskReserve:
    """The reserve file of a data directory."""

    def __init__(self, data_dir: Path, size_bytes: int | None = None) -> None:
        self.path = data_dir / RESERVE_FILE
        self.size_bytes = RESERVE_BYTES if size_bytes is None else size_bytes
        self._lock = threading.Lock()
        self.restore()

    @property
    def held(self) -> bool:
        return self.path.is_file() and self.path.stat().st_size >= self.size_bytes

    def release(self) -> None:
        """Give the reserve's room back (a write found the disk full)."""
        with self._lock:
            if self.path.exists():
                self.path.unlink()
                log.warning("the disk is full: released the %d MB reserve", self.size_bytes >> 20)

    def restore(self) -> bool:
        """Make the reserve again if there is room for it; whether it is held now."""
        with self._lock:
            if self.path.is_file() and self.path.stat().st_size >= self.size_bytes:
                return True
            try:
                with self.path.open("wb") as stream:
                    # Real blocks, not a sparse file: the room must exist to be given back.
                    os.posix_fallocate(stream.fileno(), 0, self.size_bytes)
            except OSError as error:
                self.path.unlink(missing_ok=True)
                if not is_disk_full(error):
                    raise
                return False
            return True
