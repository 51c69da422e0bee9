"""The SLAM engine: a Rao-Blackwellized particle filter (FastSLAM 1.0 with occupancy grids).

Each particle is a pose hypothesis with its own map (Probabilistic Robotics,
ch. 13). One call to :meth:`SlamEngine.update` per observation runs the
textbook loop:

1. **predict**: move every particle by a sample of the odometry motion model
   (``motion_model``) for the odometry change since the last step, and for
   laser logs climb to the best local fit of the scan (``scan_matcher``);
2. **weigh**: multiply each weight by the likelihood of the scan in that
   particle's map (``likelihood_field``: end points near obstacles, and
   optionally no-return beams that would have crossed a wall) and, where walls
   meet at right angles, by how well its heading squares the scan's walls with
   the map's (``wall_directions``);
3. **update the maps**: add the scan's hits to each particle's map from its own
   pose (``occupancy_mapping`` into ``tile_map``'s copy-on-write tiles);
4. **resample** when the effective sample size drops below a threshold
   (``resampling``); maps are shared by reference, not copied.

Design choice (from the feasibility prototype, docs/slam_tuning.md): a
particle's map holds only *hits*. The likelihood field needs obstacles only,
and free-space updates for every particle were two thirds of the time. Free
space is drawn once per step from the best particle's pose into one shared free
layer, and the exports rebuild the whole map (hits and free space) along the
best particle's trajectory (``map_rebuild``). What the live viewers are sent is
kept by ``live_map``.

``mode="single"`` is the student project's approach for comparison: the
particles still filter the pose, but there is one map, updated from the best pose.

API (stable; the live service and the offline runner call it):

    engine = SlamEngine(sensor, SlamSettings.for_sensor(sensor, particles=100), start_pose)
    estimate = engine.update(observation)    # -> SlamEstimate, once per scan
    tiles = engine.changed_tiles()           # -> tiles changed since the last call, per frame
    grid = engine.best_map()                 # -> OccupancyGrid (dense, rows-down, + trajectory)
    engine.memory_bytes_per_particle()

Frames: the first observation's odometry pose is placed at ``start_pose`` of
the map frame, (0, 0, 0) unless the caller knows better: a simulated run starts
at the world's start pose, so that its map lies on the world image cell for cell.
Every pose, map, tile and trajectory the engine returns is in that map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from backend.slam.cone_model import echo_offsets_rad
from backend.slam.geometry import SensorGeometry, beam_endpoints, returned_beams
from backend.slam.grid_map import OccupancyGrid
from backend.slam.live_map import CallLog, ChangedTile, LiveMap
from backend.slam.loop_closure import LoopCloser
from backend.slam.map_hygiene import CONFIRMED_FACTOR
from backend.slam.map_rebuild import dense_grid, free_layer_along, hits_along
from backend.slam.motion_model import OdometryDelta, decompose
from backend.slam.observation import Observation
from backend.slam.occupancy_mapping import free_cells, integrate_hits, redundant_beam_stride
from backend.slam.pose import Pose, compose, relative, wrap_angle, wrap_angles
from backend.slam.resampling import (
    effective_sample_size,
    normalise_log_weights,
    systematic_resample,
)
from backend.slam.settings import SlamSettings
from backend.slam.settled_free_space import SettledFreeSpace
from backend.slam.trajectory import AncestryTrajectories
from backend.slam.wall_directions import WallDirections, WallSegments, wall_segments

ORIGIN = Pose(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SlamEstimate:
    """What one update returns. Poses are in the map frame (first odometry pose = start pose)."""

    step: int  # 0 for the first observation, counting every update call
    t: float
    best_pose: Pose  # the particle with the highest weight
    odometry: Pose  # the observation's odometry pose in the map frame: dead reckoning, to compare
    mean_pose: Pose  # weighted mean, circular mean for theta
    # (3, 3) weighted covariance of x, y, theta (theta wrapped around the mean)
    covariance: np.ndarray
    effective_sample_size: float
    particles: np.ndarray  # (N, 4): x, y, theta, weight (weights sum to 1)
    # (B, 2) beam end points from the best pose (a cone's at its echo's bearing, cone_model);
    # NaN rows: no return
    scan_points_m: np.ndarray
    best_index: int
    # The best particle's path, one row (t, x, y, theta) per update call: rows path_from … of
    # it, the last being this call's best pose. Earlier rows are as the last estimate gave them
    # (a new best particle rewrites only where its path differs from the previous one's).
    path_from: int
    path: np.ndarray
    resampled: bool
    processed: bool  # False when the robot had not moved enough (min_travel_m / min_turn_rad)
    stats: dict[str, float] = field(default_factory=dict)  # map memory per particle, unique tiles


class SlamEngine:
    """The particle filter and its maps; one instance per run."""

    def __init__(
        self,
        sensor: SensorGeometry,
        settings: SlamSettings | None = None,
        start_pose: Pose = ORIGIN,
    ) -> None:
        """``start_pose``: where the first observation's odometry pose lies in the map frame."""
        self.sensor = sensor
        x, y, theta = (float(v) for v in start_pose)
        self.start_pose = Pose(x, y, theta if -math.pi <= theta < math.pi else wrap_angle(theta))
        self.settings = settings if settings is not None else SlamSettings.for_sensor(sensor)
        s = self.settings
        n = s.particles
        self._rng = np.random.default_rng(s.seed)
        self._motion = s.motion_model()
        self._field = s.likelihood_field(sensor)
        self._mapper = s.inverse_sensor_model()
        self._matcher = s.scan_matcher(sensor)
        reach = (
            sensor.max_range_m
            if s.free_range_m is None
            else min(sensor.max_range_m, s.free_range_m)
        )
        self._free_stride = redundant_beam_stride(sensor, s.resolution_m, reach)
        self._rbpf = s.mode == "rbpf"
        self._hits = s.hit_maps(n if self._rbpf else 1)
        self._free = s.free_layer()
        self._map_ids = np.arange(n) if self._rbpf else np.zeros(n, dtype=np.int64)
        self._walls = (
            WallDirections(n, s.wall_outlier_share, s.wall_gain) if s.rectilinear_walls else None
        )
        self._poses = np.tile(np.array(self.start_pose, dtype=np.float64), (n, 1))
        self._weights = np.full(n, 1.0 / n)
        self._best = 0
        self._odom0: Pose | None = None
        self._last_odom = self.start_pose  # odometry (map frame) at the last processed step
        self._history = AncestryTrajectories()
        self._scans: list[np.ndarray] = []  # the processed scans, for the export's map rebuild
        self._scan_odometry: list[Pose] = []  # the odometry (map frame) at each processed scan
        self._loop_closer = (
            LoopCloser(sensor, self._motion, s.loop_closure) if s.loop_closure else None
        )
        self._closed: tuple[tuple[int, int], np.ndarray] | None = None  # cached final path
        self._calls = CallLog()  # (t, processed step, odometry since it) per update call
        self._live = LiveMap(
            s.resolution_m,
            s.tile_size_cells,
            confirmed_log_odds=CONFIRMED_FACTOR * s.occupied_log_odds,  # map hygiene's rule 1
        )
        self._settled_free = SettledFreeSpace(sensor, s)  # what settle_free_space drew last
        self._step = 0
        # The live map is the rebuilt one (settle_free_space, no update since).
        self._settled = False

    # ----------------------------------------------------------------- the loop

    def update(self, observation: Observation) -> SlamEstimate:
        """Take one observation (odometry pose, scan, time) and return the new estimate."""
        ranges = np.asarray(observation.ranges_m, dtype=np.float64)
        if ranges.shape != (self.sensor.beam_count,):
            raise ValueError(
                f"scan has {ranges.size} ranges; the sensor has {self.sensor.beam_count} beams"
            )
        odom = Pose(*(float(v) for v in observation.odom))
        self._settled = False
        if self._odom0 is None:
            self._odom0 = odom
        local = self._in_map_frame(odom)
        resampled = False
        processed = True
        if not self._history:
            self._first_scan(ranges)
        else:
            delta = decompose(self._last_odom, local)
            if self._moved_enough(delta):
                resampled = self._filter_step(ranges, delta)
            else:
                processed = False
        if processed:
            self._last_odom = local
            self._scans.append(ranges)
            self._scan_odometry.append(local)
        since = relative(self._last_odom, local)
        self._calls.append(float(observation.t), len(self._history) - 1, since)
        estimate = self._estimate(observation.t, ranges, since, resampled, processed, local)
        self._step += 1
        return estimate

    def _in_map_frame(self, odom: Pose) -> Pose:
        """An odometry pose in the map frame: its motion since the first observation, from
        ``start_pose`` (at the origin composing would only add rounding, so it is skipped)."""
        assert self._odom0 is not None
        moved = relative(self._odom0, odom)
        return moved if self.start_pose == ORIGIN else compose(self.start_pose, moved)

    def _moved_enough(self, delta: OdometryDelta) -> bool:
        """GMapping's rule: filter a scan after min_travel_m of travel or min_turn_rad of
        turning since the last filtered one; a threshold of 0 is no threshold, both 0 is
        every scan."""
        travel, turn = self.settings.min_travel_m, self.settings.min_turn_rad
        if travel <= 0.0 and turn <= 0.0:
            return True
        return (travel > 0.0 and abs(delta.trans) >= travel) or (
            turn > 0.0 and abs(wrap_angle(delta.rot1 + delta.rot2)) >= turn
        )

    def _first_scan(self, ranges: np.ndarray) -> None:
        """All particles start at the start pose and share the map of the first scan."""
        start = self._poses[:1]
        fx, fy = free_cells(start[0], ranges, self.sensor, self.settings.resolution_m, self._mapper)
        integrate_hits(self._hits, np.array([0]), start, ranges, self.sensor, self._mapper)
        self._free.add(np.array(0), fx, fy, self._mapper.log_odds_miss, cells_unique=True)
        if self._rbpf:
            self._hits.share(0)
        if self._walls is not None:
            self._walls.add(self._poses[:, 2], wall_segments(ranges, self.sensor))
        self._history.append(self._poses, None)

    def _filter_step(self, ranges: np.ndarray, delta: OdometryDelta) -> bool:
        """Predict, weigh, update the maps, resample; returns whether it resampled."""
        walls = wall_segments(ranges, self.sensor) if self._walls is not None else None
        self._predict(ranges, delta)
        self._weigh(ranges, walls)
        self._update_maps(ranges, walls)
        parents = self._resample()
        self._history.append(self._poses, parents)
        return parents is not None

    def _predict(self, ranges: np.ndarray, delta: OdometryDelta) -> None:
        """Move every particle by a sample of the motion model; with scan matching (laser
        logs), climb from there to the best local fit of the scan in its own map."""
        self._poses = self._motion.sample(self._poses, delta, self._rng)
        if self._matcher is not None:
            self._poses, _ = self._matcher.refine(
                self._hits, self._map_ids, self._poses, ranges, self.sensor
            )

    def _weigh(self, ranges: np.ndarray, walls: WallSegments | None) -> None:
        """Multiply each weight by the likelihood of the scan (and of its walls' directions)
        in the particle's map, and find the best particle."""
        log_likelihood = self._field.log_likelihood(
            self._hits, self._map_ids, self._poses, ranges, self.sensor
        )
        if self._walls is not None and walls is not None:
            log_likelihood += self._walls.log_likelihood(self._poses[:, 2], walls)
        with np.errstate(divide="ignore"):  # a weight that underflowed to 0 stays 0
            prior = np.log(self._weights)
        self._weights = normalise_log_weights(prior + log_likelihood)
        self._best = int(np.argmax(self._weights))

    def _update_maps(self, ranges: np.ndarray, walls: WallSegments | None) -> None:
        """Add the scan's hits to every particle's map from its pose (to the one map from the
        best pose in single mode), its free space once from the best pose, and its walls to
        every particle's wall direction."""
        if self._walls is not None and walls is not None:
            self._walls.add(self._poses[:, 2], walls)
        best_pose = self._poses[self._best]
        # Free space once, from the best pose, checked against the best map before this scan.
        fx, fy = free_cells(
            best_pose,
            ranges,
            self.sensor,
            self.settings.resolution_m,
            self._mapper,
            evidence=(self._hits, int(self._map_ids[self._best])),
            beam_stride=self._free_stride,
        )
        if self._rbpf:
            integrate_hits(
                self._hits, self._map_ids, self._poses, ranges, self.sensor, self._mapper
            )
        else:
            integrate_hits(
                self._hits, np.array([0]), best_pose[None, :], ranges, self.sensor, self._mapper
            )
        self._free.add(np.array(0), fx, fy, self._mapper.log_odds_miss, cells_unique=True)

    def _resample(self) -> np.ndarray | None:
        """Systematic resampling when the effective sample size has dropped below the
        threshold; returns each new particle's parent, or None when it did not resample."""
        n = self.settings.particles
        if effective_sample_size(self._weights) < self.settings.resample_threshold * n:
            parents = systematic_resample(self._weights, self._rng)
            self._poses = self._poses[parents]
            if self._rbpf:
                self._hits.reorder(parents)
            if self._walls is not None:
                self._walls.reorder(parents)
            self._weights = np.full(n, 1.0 / n)
            # The best particle always survives systematic resampling (its weight is ≥ 1/N).
            self._best = int(np.flatnonzero(parents == self._best)[0])
            return parents
        return None

    # --------------------------------------------------------------- estimates

    def _estimate(
        self,
        t: float,
        ranges: np.ndarray,
        since: Pose,
        resampled: bool,
        processed: bool,
        odometry: Pose,
    ) -> SlamEstimate:
        w = self._weights
        poses = self._poses
        best = compose(Pose(*poses[self._best]), since)
        mean_theta = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
        mean = Pose(float(w @ poses[:, 0]), float(w @ poses[:, 1]), mean_theta)
        d = poses - np.array(mean)
        d[:, 2] = wrap_angles(d[:, 2])
        covariance = (d * w[:, None]).T @ d
        best_arr = np.array(best).reshape(1, 3)
        returned = returned_beams(ranges, self.sensor)
        angles = np.asarray(self.sensor.beam_angles_rad)
        if self.sensor.is_cone:  # each echo where in its cone the scan says it came from
            angles = angles + echo_offsets_rad(self.sensor, ranges)
        ex, ey = beam_endpoints(best_arr, self.sensor, np.where(returned, ranges, np.nan), angles)
        path_from, path = self._live.revised_path(self._history, self._best, self._calls)
        return SlamEstimate(
            step=self._step,
            t=float(t),
            best_pose=best,
            odometry=odometry,
            mean_pose=compose(mean, since),
            covariance=covariance,
            effective_sample_size=effective_sample_size(w),
            particles=np.column_stack([poses, w]),
            scan_points_m=np.column_stack([ex[0], ey[0]]),
            best_index=self._best,
            path_from=path_from,
            path=path,
            resampled=resampled,
            processed=processed,
            stats={
                "map_memory_per_particle_bytes": self.memory_bytes_per_particle(),
                "unique_tiles": float(self._hits.unique_tile_count()),
            },
        )

    def _best_map_id(self) -> int:
        """The best particle's hit map (map 0 in single mode)."""
        return int(self._map_ids[self._best])

    def changed_tiles(self) -> list[ChangedTile]:
        """Tiles of the live map (best particle's hits plus the free layer, cleaned by the map
        hygiene) that differ from what the last call returned, in ascending (tx, ty).

        Not part of every update: the tiles cost more than the filter step itself, and a
        viewer is drawn at most a few dozen times a second, so the service calls this when it
        is about to publish. Calls may be as far apart as one likes: each returns everything
        that changed since the one before (a client copy then equals :meth:`full_map_tiles`)."""
        return self._live.changed_tiles(self._hits, self._best_map_id(), self._free)

    def full_map_tiles(self) -> list[ChangedTile]:
        """Every tile of the best map (for a client that connects mid-run)."""
        return self._live.all_tiles(self._hits, self._best_map_id(), self._free)

    # ----------------------------------------------------------------- exports

    @property
    def step_count(self) -> int:
        return self._step

    @property
    def processed_count(self) -> int:
        """Scans the filter processed (the others were placed by odometry alone)."""
        return len(self._scans)

    def best_trajectory(self) -> np.ndarray:
        """``(calls, 4)`` rows ``t, x, y, theta`` of the best particle's path, one per update call.

        Without loop closure these are the rows the live map keeps up to date as the path
        changes (the same ``compose`` of the same poses), so a long run is not read again."""
        if not len(self._calls):
            return np.zeros((0, 4))
        if self._loop_closer is None:
            return self._live.path_rows()
        return self._calls.rows(self.final_path())

    def final_path(self) -> np.ndarray:
        """``(processed scans, 3)``: the best particle's path, with loops closed if the
        settings ask for it (computed once per state of the filter)."""
        path = self._history.path(self._best)
        if self._loop_closer is None:
            return path
        key = (len(self._scans), self._best)
        if self._closed is None or self._closed[0] != key:
            odometry = np.array(self._scan_odometry, dtype=np.float64).reshape(-1, 3)
            self._closed = (key, self._loop_closer.close_loops(path, odometry, self._scans))
        return self._closed[1]

    @property
    def loops_closed(self) -> int:
        """Loop-closure edges found for the last final path (0 when loop closure is off)."""
        return self._loop_closer.loops_closed if self._loop_closer is not None else 0

    @property
    def right_angle_confidence(self) -> float | None:
        """How far the map's walls have borne out the right-angle prior, 0 (it has switched
        itself off) to 1 (it weighs in full); None when the prior is off in the settings."""
        return self._walls.confidence() if self._walls is not None else None

    def best_map(self, rebuild: bool = True) -> OccupancyGrid:
        """The best particle's map as a dense grid, with its trajectory.

        ``rebuild=True`` (exports) integrates every processed scan again along the
        best particle's final path (``map_rebuild``). Scans skipped by the update rule
        (min_travel_m) stay out: placed by odometry alone they would blur the walls.
        ``rebuild=False`` returns the live map (the best particle's hits plus the shared
        free layer). Right after :meth:`settle_free_space` in RBPF mode the two are the
        same, and the live one is returned.
        """
        s = self.settings
        settled = self._rbpf and self._settled and self._loop_closer is None
        if rebuild and self._scans and not settled:
            path = self.final_path()
            hits = hits_along(path, self._scans, self.sensor, s)
            free = free_layer_along(path, self._scans, self.sensor, s, evidence=(hits, 0))
            return dense_grid(hits, 0, free, s, self.best_trajectory())
        return dense_grid(self._hits, self._best_map_id(), self._free, s, self.best_trajectory())

    def settle_free_space(self) -> list[ChangedTile]:
        """Redraw the shared free layer along the best particle's final path, as the exports
        do, and return the tiles of the live map that changed.

        While the filter runs, free space is drawn from whichever particle is best at each
        step; which path was right is only known later. The service calls this when a run
        pauses or ends, so that the live map then shows what the downloaded files hold (in
        RBPF mode the best particle's hits already lie along that path)."""
        if self._scans:
            evidence = (self._hits, self._best_map_id())
            path = self._history.path(self._best)
            # Exactly free_layer_along(path, scans, …), drawing again only what changed since
            # the last settle (settled_free_space).
            self._free = self._settled_free.update(path, self._scans, evidence)
            # In RBPF mode the best particle's hits lie along that path: the live map now is
            # the rebuilt one, and best_map(rebuild=True) need not build it again.
            self._settled = True
            self._live.resend_all_tiles()
        return self.changed_tiles()

    # ------------------------------------------------------------------ memory

    def memory_bytes_per_particle(self) -> float:
        """Unique map tiles (shared ones once) plus reference tables, divided by the particles."""
        return (self._hits.memory_bytes() + self._free.memory_bytes()) / self.settings.particles
