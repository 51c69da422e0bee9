"""The SLAM engine: a Rao-Blackwellized particle filter (FastSLAM 1.0 with occupancy grids).

Each particle is a pose hypothesis with its own map (Probabilistic Robotics,
ch. 13). One call to :meth:`SlamEngine.update` per observation runs the
textbook loop:

1. **predict**: move every particle by a sample of the odometry motion model
   (``motion_model``) for the odometry change since the last step, and for
   laser logs climb to the best local fit of the scan (``scan_matcher``);
2. **weight**: multiply each weight by the likelihood of the scan in that
   particle's map (``likelihood_field``: end points near obstacles, and
   optionally no-return beams that would have crossed a wall);
3. **map**: add the scan's hits to each particle's map from its own pose
   (``occupancy_mapping`` into ``tile_map``'s copy-on-write tiles);
4. **resample** when the effective sample size drops below a threshold
   (``resampling``); maps are shared by reference, not copied.

Design choice (from the feasibility prototype, DESIGN.md): a particle's map
holds only *hits*. The likelihood field needs obstacles only, and free-space
updates for every particle were two thirds of the time. Free space is drawn
once per step from the best particle's pose into one shared free layer, and
the exports rebuild the whole map (hits and free space) along the best
particle's trajectory.

``mode="single"`` is the seed's approach for comparison: the particles still
filter the pose, but there is one map, updated from the best pose.

API (stable; the live service and the offline runner call it):

    engine = SlamEngine(sensor, SlamSettings.for_sensor(sensor, particles=100))
    estimate = engine.update(observation)    # -> SlamEstimate, once per scan
    grid = engine.best_map()                 # -> OccupancyGrid (dense, rows-down, + trajectory)
    engine.memory_bytes_per_particle()

Frames: the first observation's odometry pose is the map frame's origin
(0, 0, 0); every pose the engine returns is in that map frame.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from backend.slam.geometry import SensorGeometry
from backend.slam.grid_map import OccupancyGrid
from backend.slam.likelihood_field import LikelihoodField
from backend.slam.loop_closure import LoopCloser, LoopClosureSettings
from backend.slam.motion_model import OdometryDelta, OdometryMotionModel, decompose
from backend.slam.observation import Observation
from backend.slam.occupancy_mapping import (
    InverseSensorModel,
    beam_endpoints,
    display_bytes,
    free_cells,
    integrate_hits,
    redundant_beam_stride,
    returned_beams,
)
from backend.slam.pose import Pose, compose, relative, wrap_angle
from backend.slam.resampling import (
    effective_sample_size,
    normalise_log_weights,
    systematic_resample,
)
from backend.slam.scan_matcher import ScanMatcher
from backend.slam.tile_map import TiledMaps, unpack_tile_keys
from backend.slam.trajectory import AncestryTrajectories
from backend.slam.wall_directions import WallDirections, wall_segments

MODES = ("rbpf", "single")
LASER_WORDS = ("lidar", "laser", "sick", "hokuyo", "urg", "flaser", "carmen")


def is_laser(sensor: SensorGeometry) -> bool:
    """A scanning laser rather than the EV3's turret: by name, beam count or range."""
    kind = sensor.kind.lower()
    return (
        any(w in kind for w in LASER_WORDS) or sensor.beam_count >= 90 or sensor.max_range_m > 3.0
    )


@dataclass(frozen=True)
class SlamSettings:
    """Every parameter of the engine, with defaults for the EV3's 36-beam IR scan at 1 cm."""

    particles: int = 100  # 30 and 100 did about equally well (prototype and benchmark)
    mode: str = "rbpf"  # "rbpf": a map per particle; "single": one map, the seed's way
    resolution_m: float = 0.01  # 1 cm cells for EV3 mazes; 5 cm for laser logs (for_sensor)
    tile_size_cells: int = 32  # smaller tiles: cheaper copy-on-write, larger tables
    # Odometry motion model (variance form, see motion_model), close to the true odometry noise.
    # Measured on recorded wall-following runs (odometry increments against the truth, robust
    # spread): distance and turn angle are off by 2 %, heading by 0.047 rad per metre driven
    # (split over rot1 and rot2: 0.033 each), a turn on the spot moves the robot by < 0.1 mm.
    # Matching these beat 3 % everywhere: mean ATE 3.24 -> 2.89 cm (24 runs). The heading terms
    # are twice the measured ones: with the right-angle prior that costs nothing (16 runs per
    # world: the same or 0.1 cm better) and keeps particles where the true heading is when a
    # real robot slips more than the simulated one (7.5 % turn noise in the test room: at most
    # 2.4 degrees off instead of 4.7, test_wall_directions). Without the prior the measured
    # values did better (1.3x was 2.97 against 2.89 cm).
    alpha_rot_from_rot: float = 0.04**2
    alpha_rot_from_trans: float = 0.066**2
    alpha_trans_from_trans: float = 0.02**2
    alpha_trans_from_rot: float = 0.001**2
    # Likelihood field; sigma None means max(sensor noise, cell size). A gain below one tempers
    # the weights (beams are not independent, and a map of sparse 1 cm hits is a rough
    # stand-in for the walls); on the simulated EV3, 0.2 beat 0.1, 0.15, 0.3, 0.5 and 0.8.
    sigma_m: float | None = None
    window_cells: int = 2
    z_rand: float = 0.05
    max_beams: int = 60
    likelihood_gain: float = 0.2
    field_min_hits: int = 1  # hits before a cell attracts end points in the weighting
    # Penalise maps with a wall across a beam that saw nothing (likelihood_field). At gain 0.5
    # it took the simulated EV3's mean ATE from 3.2 to 2.9 cm; at gain 0.2 the difference is
    # within the noise (2.61 against 2.73 cm over 24 runs, precision 0.965 both) and it costs a
    # quarter of the time (172 against 232 scans/s at 100 particles), so it is off. Cheaper
    # forms lost the gain: samples every 3 cells (3.4 cm), at most 6 silent beams (2.8 cm).
    no_return_evidence: bool = False
    no_return_step_cells: float = 1.5  # spacing of the samples along a silent beam
    # Inverse sensor model (occupancy_mapping.InverseSensorModel): the two-hit rule.
    log_odds_hit: float = 0.85
    log_odds_miss: float = -0.4
    occupied_log_odds: float = 1.2
    free_log_odds: float = -0.35
    blocking_log_odds: float = 2.5
    guard_cells: int = 2
    free_range_m: float | None = None
    hits_max_log_odds: float = 8.0
    free_min_log_odds: float = -4.0
    # Scan matching (GMapping's proposal): hill-climbing rounds per particle; 0 = off.
    scan_match_iterations: int = 0
    scan_match_beams: int = 30
    scan_match_step_xy_m: float = 0.05
    scan_match_step_theta_rad: float = 0.03
    # Filter.
    resample_threshold: float = 0.5  # resample when ESS < this x particles
    # Process a scan only after this much travel or turning (GMapping's linearUpdate and
    # angularUpdate); skipped scans still get a pose from odometry. 0: every scan.
    min_travel_m: float = 0.0
    min_turn_rad: float = 0.0
    # Close the loops the filter missed (loop_closure), in best_trajectory and the rebuilt map;
    # None: off (the live service, whose live map follows the particles). Before the right-angle
    # prior it took loops from 3.12 to 2.63 cm; with it, the filter closes most loops itself and
    # this adds 0-0.4 cm (slam_tuning.md).
    loop_closure: LoopClosureSettings | None = None
    # Walls meet at right angles (wall_directions): each straight wall in a scan weighs the
    # particles' headings, modulo 90 degrees, against their maps' dominant wall direction; it
    # switches itself off where the walls turn out not to be square. On for IR and ultrasonic
    # (benchmark mean ATE 2.9 -> 1.7 cm, office 5.0 -> 2.6), off for lasers (for_sensor).
    rectilinear_walls: bool = True
    wall_gain: float = 1.0
    wall_outlier_share: float = 0.1
    seed: int | None = 0

    def __post_init__(self) -> None:
        if self.particles < 1:
            raise ValueError("particles must be at least 1")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise ValueError("resample_threshold is a fraction of the particles, in [0, 1]")

    @classmethod
    def for_sensor(cls, sensor: SensorGeometry, **overrides: Any) -> SlamSettings:
        """Defaults for a sensor: the EV3 values for short-range sensors, laser-log values
        (5 cm cells, larger odometry noise, scan matching) for a lidar or a long range.

        The laser values were tuned on the Intel Research Lab log (see the benchmark):
        scan matching took ATE from 0.56 m to 0.08 m; sigma 5 cm with a 3 x 3 window beat
        10 cm with 5 x 5 both in accuracy and speed."""
        if is_laser(sensor):
            base = cls(
                particles=30,  # with scan matching, 30 did as well as 100 on Intel, 3x faster
                resolution_m=0.05,
                tile_size_cells=32,
                alpha_rot_from_rot=0.1**2,
                alpha_rot_from_trans=0.1**2,
                alpha_trans_from_trans=0.1**2,
                alpha_trans_from_rot=0.05**2,
                sigma_m=0.05,
                window_cells=1,
                max_beams=60,
                likelihood_gain=0.5,
                free_range_m=20.0,
                scan_match_iterations=8,
                no_return_evidence=False,  # "no return" is 50 m away: too long to sample
                rectilinear_walls=False,
            )
        else:
            base = cls()
        return replace(base, **overrides)

    def motion_model(self) -> OdometryMotionModel:
        return OdometryMotionModel(
            self.alpha_rot_from_rot,
            self.alpha_rot_from_trans,
            self.alpha_trans_from_trans,
            self.alpha_trans_from_rot,
        )

    def likelihood_field(self, sensor: SensorGeometry) -> LikelihoodField:
        sigma = self.sigma_m
        if sigma is None:
            sigma = max(sensor.noise_sd_m, self.resolution_m)
        return LikelihoodField(
            sigma_m=sigma,
            window_cells=self.window_cells,
            z_rand=self.z_rand,
            occupied_log_odds=(self.field_min_hits - 0.5) * self.log_odds_hit,
            max_beams=self.max_beams,
            gain=self.likelihood_gain,
            no_return_step_m=(
                self.no_return_step_cells * self.resolution_m if self.no_return_evidence else None
            ),
        )

    def scan_matcher(self, sensor: SensorGeometry) -> ScanMatcher | None:
        if self.scan_match_iterations <= 0:
            return None
        return ScanMatcher(
            replace(self.likelihood_field(sensor), max_beams=self.scan_match_beams),
            iterations=self.scan_match_iterations,
            step_xy_m=self.scan_match_step_xy_m,
            step_theta_rad=self.scan_match_step_theta_rad,
        )

    def inverse_sensor_model(self) -> InverseSensorModel:
        return InverseSensorModel(
            log_odds_hit=self.log_odds_hit,
            log_odds_miss=self.log_odds_miss,
            occupied_log_odds=self.occupied_log_odds,
            free_log_odds=self.free_log_odds,
            blocking_log_odds=self.blocking_log_odds,
            guard_cells=self.guard_cells,
            free_range_m=self.free_range_m,
        )


@dataclass(frozen=True)
class ChangedTile:
    """One tile of the best particle's map, as the live view draws it.

    ``cells`` is uint8 ``(size, size)`` rows-down (row 0 is the tile's top edge):
    0 … 254 is round(254 · p(occupied)), 255 is unknown (never observed).
    The tile covers ``[x0, x0 + size·res) x [y0, y0 + size·res)`` with
    ``(x0, y0) = origin_xy_m = (tx, ty) · size · res`` in the map frame.
    """

    tx: int
    ty: int
    origin_xy_m: tuple[float, float]
    resolution_m: float
    cells: np.ndarray


@dataclass(frozen=True)
class SlamEstimate:
    """What one update returns. Poses are in the map frame (first odometry pose = origin)."""

    step: int  # 0 for the first observation, counting every update call
    t: float
    best_pose: Pose  # the particle with the highest weight
    odometry: Pose  # the observation's odometry pose in the map frame: dead reckoning, to compare
    mean_pose: Pose  # weighted mean, circular mean for theta
    covariance: (
        np.ndarray
    )  # (3, 3) weighted covariance of x, y, theta (theta wrapped around the mean)
    effective_sample_size: float
    particles: np.ndarray  # (N, 4): x, y, theta, weight (weights sum to 1)
    changed_tiles: list[ChangedTile]  # tiles of the best map that differ from the last call's
    scan_points_m: np.ndarray  # (B, 2) beam end points from the best pose; NaN rows: no return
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

    def __init__(self, sensor: SensorGeometry, settings: SlamSettings | None = None) -> None:
        self.sensor = sensor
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
        self._hits = TiledMaps(
            n if self._rbpf else 1, s.resolution_m, s.tile_size_cells, 0.0, s.hits_max_log_odds
        )
        self._free = TiledMaps(1, s.resolution_m, s.tile_size_cells, s.free_min_log_odds, 0.0)
        self._map_ids = np.arange(n) if self._rbpf else np.zeros(n, dtype=np.int64)
        self._walls = (
            WallDirections(n, s.wall_outlier_share, s.wall_gain) if s.rectilinear_walls else None
        )
        self._poses = np.zeros((n, 3))
        self._weights = np.full(n, 1.0 / n)
        self._best = 0
        self._odom0: Pose | None = None
        self._last_odom = Pose(0.0, 0.0, 0.0)  # odometry (map-aligned) at the last processed step
        self._history = AncestryTrajectories()
        self._scans: list[np.ndarray] = []  # the processed scans, for the export's map rebuild
        self._scan_odometry: list[Pose] = []  # the odometry (map frame) at each processed scan
        self._loop_closer = (
            LoopCloser(sensor, self._motion, s.loop_closure) if s.loop_closure else None
        )
        self._closed: tuple[tuple[int, int], np.ndarray] | None = None  # cached final path
        self._calls: list[tuple[float, int, Pose]] = []  # (t, processed step, odometry since it)
        self._call_steps: list[int] = []  # the processed step of each call, for bisecting
        self._live_path: list[int] = []  # particle index per processed step of the path last sent
        # What the live view was last sent: tile keys and the hits' and free layer's signatures.
        self._sent = (np.zeros(0, dtype=np.int64),) * 3
        self._step = 0
        self._settled = (
            False  # the live map is the rebuilt one (settle_free_space, no update since)
        )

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
        local = relative(self._odom0, odom)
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
        self._calls.append((float(observation.t), len(self._history) - 1, since))
        self._call_steps.append(len(self._history) - 1)
        estimate = self._estimate(observation.t, ranges, since, resampled, processed, local)
        self._step += 1
        return estimate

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
        """All particles start at the origin and share the map of the first scan."""
        origin = self._poses[:1]
        fx, fy = free_cells(
            origin[0], ranges, self.sensor, self.settings.resolution_m, self._mapper
        )
        integrate_hits(self._hits, np.array([0]), origin, ranges, self.sensor, self._mapper)
        self._free.add(np.array(0), fx, fy, self._mapper.log_odds_miss, cells_unique=True)
        if self._rbpf:
            self._hits.share(0)
        if self._walls is not None:
            self._walls.add(self._poses[:, 2], wall_segments(ranges, self.sensor))
        self._history.append(self._poses, None)

    def _filter_step(self, ranges: np.ndarray, delta: Any) -> bool:
        """Predict, weight, map, resample; returns whether it resampled."""
        n = self.settings.particles
        self._poses = self._motion.sample(self._poses, delta, self._rng)
        if self._matcher is not None:
            self._poses, _ = self._matcher.refine(
                self._hits, self._map_ids, self._poses, ranges, self.sensor
            )
        log_likelihood = self._field.log_likelihood(
            self._hits, self._map_ids, self._poses, ranges, self.sensor
        )
        if self._walls is not None:
            walls = wall_segments(ranges, self.sensor)
            log_likelihood += self._walls.log_likelihood(self._poses[:, 2], walls)
            self._walls.add(self._poses[:, 2], walls)
        with np.errstate(divide="ignore"):  # a weight that underflowed to 0 stays 0
            prior = np.log(self._weights)
        self._weights = normalise_log_weights(prior + log_likelihood)
        self._best = int(np.argmax(self._weights))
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
        parents = None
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
        self._history.append(self._poses, parents)
        return parents is not None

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
        d[:, 2] = np.mod(d[:, 2] + np.pi, 2.0 * np.pi) - np.pi
        covariance = (d * w[:, None]).T @ d
        best_arr = np.array(best).reshape(1, 3)
        returned = returned_beams(ranges, self.sensor)
        ex, ey = beam_endpoints(
            best_arr,
            self.sensor,
            np.where(returned, ranges, np.nan),
            np.asarray(self.sensor.beam_angles_rad),
        )
        path_from, path = self._revised_path()
        return SlamEstimate(
            step=self._step,
            t=float(t),
            best_pose=best,
            odometry=odometry,
            mean_pose=compose(mean, since),
            covariance=covariance,
            effective_sample_size=effective_sample_size(w),
            particles=np.column_stack([poses, w]),
            changed_tiles=self._changed_tiles(),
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

    def _revised_path(self) -> tuple[int, np.ndarray]:
        """(first call, rows t, x, y, theta) of the best path that differ from the last sent."""
        first_step = self._history.revise(self._best, self._live_path)
        first_call = min(bisect.bisect_left(self._call_steps, first_step), len(self._calls) - 1)
        base = self._call_steps[first_call]
        poses = self._history.poses_at(self._live_path, base)
        rows = []
        for t, k, since in self._calls[first_call:]:
            pose = compose(Pose(*poses[k - base]), since)
            rows.append((t, pose.x, pose.y, pose.theta))
        return first_call, np.array(rows, dtype=np.float64).reshape(-1, 4)

    def _changed_tiles(self) -> list[ChangedTile]:
        """Tiles of the best map whose content differs from what the last call sent.

        A tile's content is identified by (slot, version) in the hit tiles and in
        the free layer, so a switch of the best particle costs a comparison of
        integer arrays and sends exactly the tiles in which the two maps differ.
        """
        best_map = int(self._map_ids[self._best])
        hit_keys, hit_sigs = self._hits.tile_signatures(best_map)
        free_keys, free_sigs = self._free.tile_signatures(0)
        keys = np.union1d(hit_keys, free_keys)
        hits = np.full(keys.size, -1, dtype=np.int64)
        hits[np.searchsorted(keys, hit_keys)] = hit_sigs
        free = np.full(keys.size, -1, dtype=np.int64)
        free[np.searchsorted(keys, free_keys)] = free_sigs
        sent_keys, sent_hits, sent_free = self._sent
        at = np.minimum(np.searchsorted(sent_keys, keys), max(sent_keys.size - 1, 0))
        if sent_keys.size:
            known = sent_keys[at] == keys
            same = known & (sent_hits[at] == hits) & (sent_free[at] == free)
        else:
            same = np.zeros(keys.size, dtype=bool)
        gone = np.setdiff1d(sent_keys, keys, assume_unique=True)  # now unknown
        self._sent = (keys, hits, free)
        changed = np.union1d(keys[~same], gone)
        tx, ty = unpack_tile_keys(changed)
        return self._render_tiles(best_map, list(zip(tx.tolist(), ty.tolist(), strict=True)))

    def _render_tiles(self, map_id: int, keys: list[tuple[int, int]]) -> list[ChangedTile]:
        """Display cells of tiles of the best map (hits + free layer), rows-down."""
        if not keys:
            return []
        level = np.stack([self._hits.tile(map_id, tx, ty) for tx, ty in keys])
        level += np.stack([self._free.tile(0, tx, ty) for tx, ty in keys])
        cells = display_bytes(level)[:, ::-1]
        size_m = self.settings.tile_size_cells * self.settings.resolution_m
        return [
            ChangedTile(
                tx=tx,
                ty=ty,
                origin_xy_m=(tx * size_m, ty * size_m),
                resolution_m=self.settings.resolution_m,
                cells=np.ascontiguousarray(cells[i]),
            )
            for i, (tx, ty) in enumerate(keys)
        ]

    def full_map_tiles(self) -> list[ChangedTile]:
        """Every tile of the best map (for a client that connects mid-run)."""
        best_map = int(self._map_ids[self._best])
        keys = self._hits.tiles_of(best_map).keys() | self._free.tiles_of(0).keys()
        return self._render_tiles(best_map, sorted(keys))

    # ----------------------------------------------------------------- exports

    @property
    def step_count(self) -> int:
        return self._step

    @property
    def processed_count(self) -> int:
        """Scans the filter processed (the others were placed by odometry alone)."""
        return len(self._scans)

    def best_trajectory(self) -> np.ndarray:
        """``(calls, 4)`` rows ``t, x, y, theta`` of the best particle's path, one per update call."""
        if not self._calls:
            return np.zeros((0, 4))
        path = self.final_path()
        rows = []
        for t, k, since in self._calls:
            pose = compose(Pose(*path[k]), since)
            rows.append((t, pose.x, pose.y, pose.theta))
        return np.array(rows, dtype=np.float64)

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
        best particle's final path: first all hits, then free space with the
        blocking rule checked against those hits. Scans skipped by the update rule
        (min_travel_m) stay out: placed by odometry alone they would blur the walls. ``rebuild=False`` returns the
        live map (the best particle's hits plus the shared free layer). Right after
        :meth:`settle_free_space` in RBPF mode the two are the same, and the live one is returned.
        """
        s = self.settings
        settled = self._rbpf and self._settled and self._loop_closer is None
        if rebuild and self._scans and not settled:
            hits = TiledMaps(1, s.resolution_m, s.tile_size_cells, 0.0, s.hits_max_log_odds)
            path = self.final_path()
            for pose, ranges in zip(path, self._scans, strict=True):
                integrate_hits(
                    hits, np.array([0]), pose[None, :], ranges, self.sensor, self._mapper
                )
            return self._dense(hits, 0, self._free_layer_along(path, (hits, 0)))
        return self._dense(self._hits, int(self._map_ids[self._best]), self._free)

    def settle_free_space(self) -> list[ChangedTile]:
        """Redraw the shared free layer along the best particle's final path, as the exports
        do, and return the tiles of the live map that changed.

        While the filter runs, free space is drawn from whichever particle is best at each
        step; which path was right is only known later. The service calls this when a run
        pauses or ends, so that the live map then shows what the downloaded files hold (in
        RBPF mode the best particle's hits already lie along that path)."""
        if self._scans:
            evidence = (self._hits, int(self._map_ids[self._best]))
            self._free = self._free_layer_along(self._history.path(self._best), evidence)
            # In RBPF mode the best particle's hits lie along that path: the live map now is
            # the rebuilt one, and best_map(rebuild=True) need not build it again.
            self._settled = True
            # A new layer numbers its tiles afresh, so signatures say nothing: send every tile
            # the viewer has, or had (a tile only the old free space knew becomes unknown).
            sent_keys = self._sent[0]
            never = np.full(sent_keys.size, -2, dtype=np.int64)
            self._sent = (sent_keys, never, never)
        return self._changed_tiles()

    def _free_layer_along(self, path: np.ndarray, evidence: tuple[TiledMaps, int]) -> TiledMaps:
        """Free space of every processed scan from the poses of ``path``, each beam checked
        for blocking against the hits of ``evidence``."""
        s = self.settings
        free = TiledMaps(1, s.resolution_m, s.tile_size_cells, s.free_min_log_odds, 0.0)
        for pose, ranges in zip(path, self._scans, strict=True):
            fx, fy = free_cells(
                pose, ranges, self.sensor, s.resolution_m, self._mapper, evidence=evidence
            )
            free.add(np.array(0), fx, fy, self._mapper.log_odds_miss, cells_unique=True)
        return free

    def _dense(self, hits: TiledMaps, hit_id: int, free: TiledMaps) -> OccupancyGrid:
        s = self.settings
        bounds = [b for b in (hits.cell_bounds(hit_id), free.cell_bounds(0)) if b is not None]
        if not bounds:
            bounds = [(0, 0, 1, 1)]
        box = (
            min(b[0] for b in bounds),
            min(b[1] for b in bounds),
            max(b[2] for b in bounds),
            max(b[3] for b in bounds),
        )
        level = hits.dense(hit_id, box) + free.dense(0, box)
        return OccupancyGrid(
            log_odds=np.ascontiguousarray(level[::-1], dtype=np.float32),
            origin_xy_m=(box[0] * s.resolution_m, box[1] * s.resolution_m),
            resolution_m=s.resolution_m,
            occupied_log_odds=s.occupied_log_odds,
            free_log_odds=s.free_log_odds,
            trajectory=self.best_trajectory(),
        )

    # ------------------------------------------------------------------ memory

    def memory_bytes_per_particle(self) -> float:
        """Unique map tiles (shared ones once) plus reference tables, divided by the particles."""
        return (self._hits.memory_bytes() + self._free.memory_bytes()) / self.settings.particles
