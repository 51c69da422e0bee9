"""What viewers of a session see, kept so that any viewer can catch up in one frame.

A slow viewer must get the latest state, never an unbounded queue. So the
session keeps one store: the map tiles with a version number each, the
trajectory so far, and the latest estimate. A viewer remembers only a
:class:`Cursor` (what it has been sent); each send coalesces everything newer.

The trajectory is the best particle's path, which changes behind the robot when
another particle becomes the best. Each row remembers the update that last wrote
it; a viewer is sent every row from the first one written since its cursor
(rows are rewritten as a tail, so those versions never decrease along the path).

It also keeps the run's figures step by step (:class:`StatsHistory`, for the plots and the
time slider): the status it is given after an engine update, and each one until the next
update, are that step's row.
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from backend.service.stats_history import Row, StatsHistory, columns_of
from backend.slam.engine import SlamEstimate
from backend.slam.live_map import ChangedTile

UNKNOWN_CELL = 255
POSE_DECIMALS = 4  # the history's poses: 0.1 mm, 0.0001 rad


@dataclass(frozen=True)
class Cursor:
    """What a viewer has been sent: the reset epoch, tile version, trajectory rows, update seq."""

    epoch: int = -1
    tile_version: int = 0
    trajectory_rows: int = 0
    seq: int = -1


@dataclass
class Latest:
    """The newest estimate, as the frames carry it (map frame; truth too, in the simulator)."""

    step: int
    t: float
    best_pose: tuple[float, float, float]
    mean_pose: tuple[float, float, float]
    truth_map: tuple[float, float, float] | None
    particles: np.ndarray  # float32 (N, 4) x, y, theta, weight
    scan_points_m: np.ndarray  # float32 (B, 2), NaN rows: no return


@dataclass
class Changes:
    """Everything a viewer has not seen yet; ``full`` means start over (first frame or reset)."""

    full: bool
    seq: int
    epoch: int
    state: str
    stats: dict[str, Any]
    latest: Latest | None
    trajectory_from: int
    trajectory: np.ndarray  # float64 (K, 4) t, x, y, theta
    truth_trajectory: np.ndarray  # float64 (K, 2) true x, y in the map frame, rows as trajectory's
    odometry_trajectory: np.ndarray  # float64 (K, 2) dead-reckoning x, y, rows as trajectory's
    tiles: list[ChangedTile]
    tile_size: int
    resolution_m: float
    cursor: Cursor = field(default_factory=Cursor)
    goal_path: np.ndarray | None = None  # float64 (K, 2) the planned path to the goal, if one


class LiveView:
    """The per-session store of tiles (with versions), trajectory and latest estimate."""

    def __init__(self, tile_size: int, resolution_m: float) -> None:
        self._lock = threading.Lock()
        self.tile_size = tile_size
        self.resolution_m = resolution_m
        self._epoch = 0
        self._clear()

    def _clear(self) -> None:
        self._version = 0
        self._seq = 0
        self._tiles: dict[tuple[int, int], tuple[int, ChangedTile]] = {}
        self._known_cells: dict[tuple[int, int], int] = {}
        self._trajectory: list[tuple[float, float, float, float]] = []
        self._row_seq: list[int] = []  # the seq of the update that last wrote each row
        self._truth_trajectory: list[tuple[float, float]] = []  # NaN where the truth is unknown
        self._odometry_trajectory: list[tuple[float, float]] = []
        self._latest: Latest | None = None
        self._goal_path: np.ndarray | None = None
        self._state = "created"
        self._stats: dict[str, Any] = {}
        self.history = StatsHistory()  # this run's figures, step by step

    # ----------------------------------------------------------- the session's side

    def reset(self, state: str = "created") -> None:
        """A new run: every viewer gets a fresh snapshot."""
        with self._lock:
            self._epoch += 1
            self._clear()
            self._state = state
            self._seq += 1

    def apply(
        self,
        estimate: SlamEstimate,
        truth_map: tuple[float, float, float] | None,
        tiles: list[ChangedTile] | None = None,
    ) -> None:
        """Take one engine update: its trajectory rows, the latest estimate, and the tiles
        changed since the last ones given (``SlamEngine.changed_tiles``), if pulled this step
        (the session pulls them at a frame rate, not every step)."""
        with self._lock:
            if tiles:
                self._store_tiles(tiles)
            pose = estimate.best_pose
            first = estimate.path_from
            if first > len(self._trajectory):
                raise ValueError("the live view missed an update: its path has a gap")
            del self._trajectory[first:], self._row_seq[first:]
            self._trajectory.extend((t, x, y, theta) for t, x, y, theta in estimate.path.tolist())
            self._row_seq.extend([self._seq + 1] * (len(self._trajectory) - first))
            truth_xy = (truth_map[0], truth_map[1]) if truth_map is not None else (np.nan, np.nan)
            self._truth_trajectory.append(truth_xy)
            self._odometry_trajectory.append((estimate.odometry.x, estimate.odometry.y))
            self._latest = Latest(
                step=estimate.step,
                t=estimate.t,
                best_pose=(pose.x, pose.y, pose.theta),
                mean_pose=tuple(estimate.mean_pose),  # type: ignore[arg-type]
                truth_map=truth_map,
                particles=estimate.particles.astype(np.float32),
                scan_points_m=estimate.scan_points_m.astype(np.float32),
            )
            self._seq += 1

    def apply_tiles(self, tiles: list[ChangedTile]) -> None:
        """Take tiles that changed outside an update (the map redrawn when a run pauses)."""
        if not tiles:
            return
        with self._lock:
            self._store_tiles(tiles)
            self._seq += 1

    def apply_changes(self, changes: Changes, history_rows: Sequence[Row] = ()) -> None:
        """Mirror another view (a session's worker process keeps the original): take what
        its :meth:`changes_since` gave, and its history's rows since then. ``full`` (the
        worker's first changes) replaces the map and the path; the state stays this view's
        (the session's), the figures are the worker's."""
        with self._lock:
            if changes.full:
                self._tiles.clear()
                self._known_cells.clear()
            self._store_tiles(changes.tiles)
            first = 0 if changes.full else changes.trajectory_from
            if first > len(self._trajectory):
                raise ValueError("the mirror missed some changes: its path has a gap")
            del self._trajectory[first:], self._row_seq[first:]
            del self._truth_trajectory[first:], self._odometry_trajectory[first:]
            self._trajectory.extend(
                (t, x, y, theta) for t, x, y, theta in changes.trajectory.tolist()
            )
            self._row_seq.extend([self._seq + 1] * (len(self._trajectory) - first))
            self._truth_trajectory.extend((x, y) for x, y in changes.truth_trajectory.tolist())
            self._odometry_trajectory.extend(
                (x, y) for x, y in changes.odometry_trajectory.tolist()
            )
            if changes.latest is not None:
                self._latest = changes.latest
            self._goal_path = changes.goal_path
            self._stats = dict(changes.stats)
            self._seq += 1
        self.history.merge_rows(history_rows)

    def _store_tiles(self, tiles: list[ChangedTile]) -> None:
        for tile in tiles:
            self._version += 1
            key = (tile.tx, tile.ty)
            self._tiles[key] = (self._version, tile)
            self._known_cells[key] = int(np.count_nonzero(tile.cells != UNKNOWN_CELL))

    def set_goal_path(self, waypoints_m: np.ndarray | None) -> None:
        """The path being driven to a go-to goal, from the robot on (map frame); None: none."""
        with self._lock:
            if waypoints_m is None and self._goal_path is None:
                return
            self._goal_path = (
                None if waypoints_m is None else np.array(waypoints_m, dtype=np.float64)
            )
            self._seq += 1

    def set_status(self, state: str, stats: dict[str, Any]) -> None:
        """The session's state and figures, which are also the newest step's row of the
        history (until the next update, each status replaces it)."""
        with self._lock:
            latest = self._latest
            if latest is not None:
                truth = latest.truth_map
                self.history.record(latest.step, stats, truth[:2] if truth is not None else None)
            if state != self._state or stats != self._stats:
                self._state = state
                self._stats = dict(stats)
                self._seq += 1

    @property
    def seq(self) -> int:
        """Grows with every change; a viewer whose cursor has this seq is up to date."""
        return self._seq

    def known_area_m2(self) -> float:
        with self._lock:
            return sum(self._known_cells.values()) * self.resolution_m**2

    def history_columns(self, since: int | None = None) -> dict[str, Any]:
        """The history's rows after step ``since`` as columns (``stats_history.columns_of``),
        with ``pose``: the best path's pose at each row's step, as the path stands now."""
        history = self.history
        rows = history.rows(since)  # the history has a lock of its own: not the view's
        with self._lock:  # the path's rows, between two updates
            trajectory = self._trajectory
            poses = [
                trajectory[int(row[0])][1:] if int(row[0]) < len(trajectory) else None
                for row in rows
            ]
        columns = columns_of(rows, history.stride, history.last_step)
        columns["pose"] = [
            None if pose is None else [round(value, POSE_DECIMALS) for value in pose]
            for pose in poses
        ]
        return columns

    def tiles(self) -> dict[tuple[int, int], np.ndarray]:
        """Current cells of every tile, by (tx, ty): what a viewer should have rebuilt."""
        with self._lock:
            return {key: tile.cells for key, (_, tile) in self._tiles.items()}

    # ------------------------------------------------------------- the viewer's side

    def changes_since(self, cursor: Cursor) -> Changes | None:
        """What is new for a viewer (everything after a reset or on the first call), or None."""
        with self._lock:
            full = cursor.epoch != self._epoch
            if not full and cursor.seq == self._seq:
                return None
            tile_from = 0 if full else cursor.tile_version
            rows_from = (
                0
                if full
                else min(cursor.trajectory_rows, bisect.bisect_right(self._row_seq, cursor.seq))
            )
            tiles = [tile for version, tile in self._tiles.values() if version > tile_from]
            trajectory = np.asarray(self._trajectory[rows_from:], dtype=np.float64).reshape(-1, 4)
            truth_trajectory = np.asarray(
                self._truth_trajectory[rows_from:], dtype=np.float64
            ).reshape(-1, 2)
            odometry_trajectory = np.asarray(
                self._odometry_trajectory[rows_from:], dtype=np.float64
            ).reshape(-1, 2)
            changes = Changes(
                full=full,
                seq=self._seq,
                epoch=self._epoch,
                state=self._state,
                stats=dict(self._stats),
                latest=self._latest,
                trajectory_from=rows_from,
                trajectory=trajectory,
                truth_trajectory=truth_trajectory,
                odometry_trajectory=odometry_trajectory,
                tiles=sorted(tiles, key=lambda t: (t.ty, t.tx)),
                tile_size=self.tile_size,
                resolution_m=self.resolution_m,
                cursor=Cursor(self._epoch, self._version, len(self._trajectory), self._seq),
                goal_path=self._goal_path,
            )
        return changes
