"""Every parameter of the SLAM engine in one frozen dataclass, with the defaults per sensor.

The engine builds its parts (motion model, likelihood field, scan matcher,
inverse sensor model, tile maps) from these settings; ``for_sensor`` picks the
EV3 or the laser-log defaults. A parameter that belongs to one part has its
default there (``OdometryMotionModel.alpha_rot_from_rot``, ...), and the field
here refers to it, so that each default exists once. How each value was
measured: docs/slam_tuning.md, "Why the defaults are what they are".

When the filter takes a scan is chosen per sensor in one place,
:data:`UPDATE_THRESHOLDS` (read by :func:`update_thresholds`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from backend.slam.geometry import SensorGeometry
from backend.slam.likelihood_field import LikelihoodField
from backend.slam.loop_closure import LoopClosureSettings
from backend.slam.motion_model import OdometryMotionModel
from backend.slam.occupancy_mapping import InverseSensorModel
from backend.slam.scan_matcher import ScanMatcher
from backend.slam.tile_map import TiledMaps
from backend.slam.wall_directions import WallDirections

MODES = ("rbpf", "single")
LASER_WORDS = ("lidar", "laser", "sick", "hokuyo", "urg", "flaser", "carmen")


def is_laser(sensor: SensorGeometry) -> bool:
    """A scanning laser rather than the EV3's turret: by name, beam count or range."""
    kind = sensor.kind.lower()
    return (
        any(w in kind for w in LASER_WORDS) or sensor.beam_count >= 90 or sensor.max_range_m > 3.0
    )


@dataclass(frozen=True)
class UpdateThresholds:
    """Filter a scan only after this much travel or turning since the last filtered one
    (GMapping's linearUpdate / angularUpdate, slam_toolbox's minimum_travel_distance /
    minimum_travel_heading); the scans between are placed by odometry. 0 and 0: every scan."""

    travel_m: float
    turn_rad: float


# When the filter takes a scan, per kind of sensor: the one place this is chosen
# (docs/slam_tuning.md, "Laser update thresholds").
# * "ev3" (the IR and ultrasonic turrets): every scan. The EV3 scans only when it has
#   stopped after a move, a few centimetres to 20 cm apart, and each of its 36 beams counts.
# * "laser" (a lidar, the CARMEN and BreezySLAM logs): a laser scans at 10 Hz or so while
#   the robot drives (exp1: 756 scans 6 cm apart), so most scans repeat the one before.
#   GMapping's linearUpdate (1.0 m), but a turn threshold of 0.15 rad instead of GMapping's
#   and slam_toolbox's 0.5 rad: turns are where the odometry errs (on exp1 and exp2 it is
#   0.14 rad off per 0.25 rad turned), and 0.5 rad bent more of the maps. exp1: 104 of 756
#   scans filtered. Intel's scans are already far apart (median 0.67 m, 0.39 rad): 893 of
#   910 filtered, ATE within the filter seeds' spread.
UPDATE_THRESHOLDS: dict[str, UpdateThresholds] = {
    "ev3": UpdateThresholds(travel_m=0.0, turn_rad=0.0),
    "laser": UpdateThresholds(travel_m=1.0, turn_rad=0.15),
}


def update_thresholds(sensor: SensorGeometry) -> UpdateThresholds:
    """The update thresholds for a sensor: the laser ones for a laser (:func:`is_laser`),
    the EV3's (every scan) for anything else."""
    return UPDATE_THRESHOLDS["laser" if is_laser(sensor) else "ev3"]


@dataclass(frozen=True)
class SlamSettings:
    """Every parameter of the engine, with defaults for the EV3's 36-beam IR scan at 1 cm.

    ATE figures are the benchmark's mean over simulated wall-following runs."""

    particles: int = 100  # 30 and 100 did about equally well (feasibility prototype and benchmark)
    mode: str = "rbpf"  # "rbpf": a map per particle; "single": one map, the student project's way
    resolution_m: float = 0.01  # 1 cm cells for EV3 mazes; 5 cm for laser logs (for_sensor)
    tile_size_cells: int = 32  # smaller tiles: cheaper copy-on-write, larger tables

    # Odometry motion model (motion_model), fitted to the measured odometry error of recorded
    # runs (ATE 2.89 cm, against 3.24 with the earlier 3 %); the heading terms are doubled.
    # Turn error per radian turned: twice the measured 2 %, for robots that slip more.
    alpha_rot_from_rot: float = OdometryMotionModel.alpha_rot_from_rot
    # Heading error per metre driven: twice the measured 0.033 rad (per rotation).
    alpha_rot_from_trans: float = OdometryMotionModel.alpha_rot_from_trans
    # Distance error per metre driven: the measured 2 %.
    alpha_trans_from_trans: float = OdometryMotionModel.alpha_trans_from_trans
    # Distance error per radian turned: a turn on the spot moves the robot by < 0.1 mm.
    alpha_trans_from_rot: float = OdometryMotionModel.alpha_trans_from_rot

    # Likelihood field (likelihood_field): how well a scan's end points fit a particle's map.
    # Spread of an end point around its wall; None: max(sensor noise, cell size).
    sigma_m: float | None = None
    # The nearest hit is searched within ± this many cells; 7 x 7 cost 25 % more for nothing.
    window_cells: int = LikelihoodField.window_cells
    # Floor for outliers and unmapped space; 0.02 did worse, 0.15 the same.
    z_rand: float = LikelihoodField.z_rand
    # At most this many beams are scored: a laser's hundreds are not independent.
    max_beams: int = LikelihoodField.max_beams
    # Tempers the weights (sparse 1 cm hits are a rough stand-in for walls): 0.2 beat 0.1-0.8.
    likelihood_gain: float = LikelihoodField.gain
    # Hits before a cell attracts end points; 2 did far worse (ATE 4.43 against 3.11 cm).
    field_min_hits: int = 1
    # Penalise walls across beams that saw nothing: within the noise at gain 0.2, 25 % slower.
    no_return_evidence: bool = False
    # Spacing of the samples along a silent beam.
    no_return_step_cells: float = 1.5

    # Inverse sensor model (occupancy_mapping): the two-hit rule, which keeps wrong IR readings out.
    # A hit: one stays below occupied_log_odds, two exceed it.
    log_odds_hit: float = InverseSensorModel.log_odds_hit
    # A pass along a beam.
    log_odds_miss: float = InverseSensorModel.log_odds_miss
    # Occupied at or above (two hits), free at or below (one clean pass).
    occupied_log_odds: float = InverseSensorModel.occupied_log_odds
    free_log_odds: float = InverseSensorModel.free_log_odds
    # A beam whose free path crosses a cell this strong (three hits) went through a wall.
    blocking_log_odds: float = InverseSensorModel.blocking_log_odds
    # Cells before a beam's end not checked for blocking (range noise).
    guard_cells: int = InverseSensorModel.guard_cells
    # How far a beam clears space at most (None: its whole length; 20 m for lasers).
    free_range_m: float | None = InverseSensorModel.free_range_m
    # Saturation of the hit maps (about ten hits) and of the free layer (ten passes).
    hits_max_log_odds: float = 8.0
    free_min_log_odds: float = -4.0

    # Scan matching (scan_matcher): GMapping's proposal, for laser logs.
    # Hill-climbing rounds per particle; 0: off (at 36 IR beams it did worse, 5.4 against 3.0 cm).
    scan_match_iterations: int = 0
    # Beams scored while climbing, and the first steps of the climb.
    scan_match_beams: int = 30
    scan_match_step_xy_m: float = ScanMatcher.step_xy_m
    scan_match_step_theta_rad: float = ScanMatcher.step_theta_rad

    # The filter.
    # Resample when the effective sample size < this x particles (0.3 the same, 0.7 worse).
    resample_threshold: float = 0.5
    # Filter a scan only after this much travel or turning (GMapping's linearUpdate and
    # angularUpdate); the other scans are placed by odometry. 0: no threshold; both 0: every
    # scan (the EV3's default). for_sensor takes them from UPDATE_THRESHOLDS.
    min_travel_m: float = UPDATE_THRESHOLDS["ev3"].travel_m
    min_turn_rad: float = UPDATE_THRESHOLDS["ev3"].turn_rad
    # Close the loops the filter missed (loop_closure), for the exports; adds 0-0.4 cm now that
    # the right-angle prior closes most loops. None: off (the live service).
    loop_closure: LoopClosureSettings | None = None

    # Walls meet at right angles (wall_directions); the prior switches itself off where not.
    # On for IR and ultrasonic (ATE 2.9 -> 1.7 cm, office 5.0 -> 2.6), off for lasers.
    rectilinear_walls: bool = True
    # The weight of a scan's walls, and how much a wall at an odd angle may cost.
    wall_gain: float = WallDirections.GAIN
    wall_outlier_share: float = WallDirections.OUTLIER_SHARE

    seed: int | None = 0  # the filter's random seed; None: a fresh one each run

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
        (5 cm cells, larger odometry noise, scan matching, update thresholds) for a lidar or
        a long range; ``overrides`` (the CLI's flags, a session's settings) win over both.

        The laser values were tuned on the Intel Research Lab log (see the benchmark):
        scan matching took ATE from 0.56 m to 0.08 m; sigma 5 cm with a 3 x 3 window beat
        10 cm with 5 x 5 both in accuracy and speed. The update thresholds come from
        :func:`update_thresholds`."""
        thresholds = update_thresholds(sensor)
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
        base = replace(base, min_travel_m=thresholds.travel_m, min_turn_rad=thresholds.turn_rad)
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

    def hit_maps(self, count: int) -> TiledMaps:
        """Empty maps for the hits (``count`` of them: one per particle, or one)."""
        return TiledMaps(
            count, self.resolution_m, self.tile_size_cells, 0.0, self.hits_max_log_odds
        )

    def free_layer(self) -> TiledMaps:
        """An empty free-space layer (one map, shared by all particles)."""
        return TiledMaps(1, self.resolution_m, self.tile_size_cells, self.free_min_log_odds, 0.0)
