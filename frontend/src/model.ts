/**
 * What the dashboard knows about the session it shows, rebuilt from the stream's frames:
 * a snapshot starts over (new epoch or a reconnect), an update adds what changed. Pure logic
 * (no DOM) apart from the tile cache's bitmaps, which are made lazily by the renderer.
 */

import { type Frame, type FrameMeta, type GoalReport, type Stats, type WorldPlacement, sectionOf } from "./protocol";
import type { ShownState } from "./session_state";
import { type SurfaceFactory, TileCache } from "./tile_cache";

export type Pose3 = [number, number, number];

/** A growable list of (x, y) points, flat in a Float64Array. */
export class Polyline {
  points = new Float64Array(512);
  length = 0;

  clear(): void {
    this.length = 0;
  }

  truncate(rows: number): void {
    this.length = Math.min(this.length, Math.max(0, rows));
  }

  push(x: number, y: number): void {
    if (2 * (this.length + 1) > this.points.length) {
      const bigger = new Float64Array(this.points.length * 2);
      bigger.set(this.points);
      this.points = bigger;
    }
    this.points[2 * this.length] = x;
    this.points[2 * this.length + 1] = y;
    this.length += 1;
  }
}

export class SessionModel {
  readonly tiles: TileCache;
  sessionId: string | null = null;
  epoch = -1;
  seq = -1;
  state: ShownState = "none";
  stats: Stats = {};
  step: number | null = null;
  pose: Pose3 | null = null;
  meanPose: Pose3 | null = null;
  truth: Pose3 | null = null;
  world: WorldPlacement | null = null;
  particles: Float32Array = new Float32Array(0);
  scan: Float32Array = new Float32Array(0);
  /** The estimated path: the best particle's, as the server sends it (its tail may be rewritten). */
  readonly trajectory = new Polyline();
  /** Dead reckoning: where the odometry alone puts the robot, row for row with `trajectory`. */
  readonly odometryPath = new Polyline();
  /** The true path in the simulator: the `truth_trajectory` section, or each frame's `truth`. */
  readonly truthPath = new Polyline();
  /** The planned path to the go-to goal (x, y pairs, map frame), empty when none is driven to. */
  goalPath: Float64Array = new Float64Array(0);
  framesApplied = 0;
  /** Set by every change; the renderer clears it when it has drawn. */
  dirty = true;
  /** Set when a snapshot arrived, so the view can fit the new map once. */
  fresh = false;

  constructor(surfaces: SurfaceFactory) {
    this.tiles = new TileCache(surfaces);
  }

  /** The last go-to goal, from the stats (null: none since the run began). */
  get goal(): GoalReport | null {
    return this.stats.goal ?? null;
  }

  /** Forget everything (a different session, or none). */
  reset(sessionId: string | null): void {
    this.sessionId = sessionId;
    this.epoch = -1;
    this.seq = -1;
    this.state = sessionId === null ? "none" : "connecting";
    this.stats = {};
    this.step = null;
    this.pose = this.meanPose = this.truth = null;
    this.particles = new Float32Array(0);
    this.scan = new Float32Array(0);
    this.goalPath = new Float64Array(0);
    this.trajectory.clear();
    this.truthPath.clear();
    this.odometryPath.clear();
    this.tiles.clear(this.tiles.tileSize, this.tiles.resolutionM);
    this.dirty = true;
  }

  /**
   * Take one snapshot or update frame. Returns false for an update that does not follow what
   * the model holds (another epoch, or before any snapshot): the caller should resynchronise.
   */
  apply(frame: Frame): boolean {
    if (frame.type === "error") return true;
    const meta: FrameMeta = frame.meta;
    if (frame.type === "snapshot") {
      this.epoch = meta.epoch;
      this.tiles.clear(meta.tile.size, meta.tile.resolution_m);
      this.trajectory.clear();
      this.truthPath.clear();
      this.odometryPath.clear();
      this.world = meta.world ?? null;
      this.particles = new Float32Array(0);
      this.scan = new Float32Array(0);
      this.fresh = true;
    } else if (meta.epoch !== this.epoch) {
      return false;
    }
    this.sessionId = meta.session;
    this.seq = meta.seq;
    this.state = meta.state;
    this.stats = meta.stats ?? {};
    this.step = meta.step;
    this.pose = meta.pose;
    this.meanPose = meta.mean_pose;
    const truthTrajectory = sectionOf(frame, "truth_trajectory", Float64Array);
    if (truthTrajectory !== null) {
      // The server's true path, rows aligned with the trajectory's: complete after a reconnect.
      this.truthPath.truncate(meta.trajectory_from);
      const rows = truthTrajectory.data.length / 2;
      for (let i = 0; i < rows; i += 1) {
        this.truthPath.push(truthTrajectory.data[2 * i] as number, truthTrajectory.data[2 * i + 1] as number);
      }
    } else if (meta.truth !== null && meta.truth !== undefined) {
      const last = this.truthPath.length - 1;
      const moved =
        last < 0 ||
        this.truthPath.points[2 * last] !== meta.truth[0] ||
        this.truthPath.points[2 * last + 1] !== meta.truth[1];
      if (moved) this.truthPath.push(meta.truth[0], meta.truth[1]);
    }
    this.truth = meta.truth;

    const particles = sectionOf(frame, "particles", Float32Array);
    if (particles !== null) this.particles = particles.data.slice();
    const scan = sectionOf(frame, "scan", Float32Array);
    if (scan !== null) this.scan = scan.data.slice();
    // every frame carries the whole path while a goal is driven to, and none otherwise
    const goalPath = sectionOf(frame, "goal_path", Float64Array);
    this.goalPath = goalPath !== null ? goalPath.data.slice() : new Float64Array(0);

    const odometry = sectionOf(frame, "odometry_trajectory", Float64Array);
    if (odometry !== null) {
      this.odometryPath.truncate(meta.trajectory_from);
      for (let i = 0; i < odometry.data.length / 2; i += 1) {
        this.odometryPath.push(odometry.data[2 * i] as number, odometry.data[2 * i + 1] as number);
      }
    }

    const trajectory = sectionOf(frame, "trajectory", Float64Array);
    if (trajectory !== null) {
      // rows trajectory_from … ; a gap or overlap is resolved in favour of the server
      this.trajectory.truncate(meta.trajectory_from);
      const rows = trajectory.data.length / 4;
      for (let i = 0; i < rows; i += 1) {
        this.trajectory.push(trajectory.data[4 * i + 1] as number, trajectory.data[4 * i + 2] as number);
      }
    }

    const xy = sectionOf(frame, "tile_xy", Int32Array);
    const cells = sectionOf(frame, "tile_cells", Uint8Array);
    if (xy !== null && cells !== null) {
      const size = cells.shape[1] ?? meta.tile.size;
      if (size !== this.tiles.tileSize) {
        if (frame.type === "update") return false;
        this.tiles.setTileSize(size);
      }
      this.tiles.apply(xy.data, cells.data);
    }
    this.framesApplied += 1;
    this.dirty = true;
    return true;
  }
}
