/**
 * Draws the session on the map canvas, in requestAnimationFrame and only when something changed.
 * The renderer owns the view (pan, zoom, the display rotation) and the frame loop; what is drawn
 * is a list of layers (src/layers/), bottom to top: the true world, the map tiles, the true,
 * dead-reckoning and estimated paths, the scan, the particles, the true robot, the robot, the
 * go-to goal, the measuring tool and the scale bar.
 */

import { GoalLayer } from "./layers/goal_layer";
import type { Affine, Layer, LayerToggles, LayerView, MapScene, ScrubbedStep } from "./layers/layer";
import { MeasureLayer } from "./layers/measure_layer";
import { ParticlesLayer } from "./layers/particles_layer";
import { odometryPathLayer, trajectoryLayer, truthPathLayer } from "./layers/path_layer";
import { RobotLayer, TruthRobotLayer } from "./layers/robot_layer";
import { ScaleBarLayer } from "./layers/scale_bar_layer";
import { ScanLayer } from "./layers/scan_layer";
import { TilesLayer } from "./layers/tiles_layer";
import { WorldLayer } from "./layers/world_layer";
import { MeasureTool } from "./measure";
import type { Pose3, SessionModel } from "./model";
import type { WorldPlacement } from "./protocol";
import { View } from "./view";

/** Unknown space: the canvas is cleared to it. */
const BACKGROUND = "#c9ced6";

export class Renderer {
  readonly view = new View();
  readonly layers: LayerToggles = {
    world: true,
    truth: true,
    odometry: false,
    particles: true,
    scan: true,
    trajectory: true,
  };
  framesDrawn = 0;
  /** The measuring tool's points (drawn by its layer). */
  readonly measureTool = new MeasureTool();
  /** The robot link is down: the robot is drawn stale. */
  linkLost = false;
  /** A step picked on the time slider (null: the latest). */
  scrub: ScrubbedStep | null = null;
  /** Milliseconds the last draws took (a moving average). */
  drawMs = 0;
  /** Milliseconds the last draw took. */
  lastDrawMs = 0;
  private readonly context: CanvasRenderingContext2D;
  private dpr = 1;
  private needsDraw = true;
  private running = false;
  private readonly goalLayer = new GoalLayer();
  /** Bottom to top. */
  private readonly stack: readonly Layer[] = [
    new WorldLayer(),
    new TilesLayer(() => this.screenRectInMap()),
    truthPathLayer,
    odometryPathLayer,
    trajectoryLayer,
    new ScanLayer(),
    new ParticlesLayer(),
    new TruthRobotLayer(),
    new RobotLayer(),
    this.goalLayer,
    new MeasureLayer(this.measureTool),
    new ScaleBarLayer(),
  ];
  /** A world to show before any session exists: the selected world, in the world frame. */
  preview: WorldPlacement | null = null;
  /** Where the robot of the preview starts (the preview's map frame). */
  previewStart: Pose3 = [0, 0, 0];
  /** Called after each drawn frame (the stats panel hooks in here). */
  onDrawn: (() => void) | null = null;
  /**
   * The map frame → screen affine (x' = a·x + c·y + e, y' = b·x + d·y + f, CSS pixels): the view's
   * pan and zoom after the display rotation, which turns the map frame by the multiple of 90°
   * closest to the map's heading in the world, so a simulated maze looks as in its thumbnail.
   */
  private m: Affine = { a: 1, b: 0, c: 0, d: -1, e: 0, f: 0 };
  private quarterTurns = 0;

  constructor(
    readonly canvas: HTMLCanvasElement,
    readonly model: SessionModel,
  ) {
    const context = canvas.getContext("2d", { alpha: false });
    if (context === null) throw new Error("this browser gives no 2D canvas context");
    this.context = context;
    this.resize();
  }

  /** Match the canvas's pixels to its CSS size (and the screen's pixel ratio). */
  resize(): void {
    const rect = this.canvas.getBoundingClientRect();
    this.dpr = window.devicePixelRatio || 1;
    const width = Math.max(1, Math.round(rect.width * this.dpr));
    const height = Math.max(1, Math.round(rect.height * this.dpr));
    if (this.canvas.width !== width || this.canvas.height !== height) {
      this.canvas.width = width;
      this.canvas.height = height;
    }
    this.view.resize(rect.width, rect.height);
    this.invalidate();
  }

  invalidate(): void {
    this.needsDraw = true;
  }

  /** Draw on each animation frame that has something new; never more than once a frame. */
  start(): void {
    if (this.running) return;
    this.running = true;
    const tick = (): void => {
      if (!this.running) return;
      if (this.needsDraw || this.model.dirty) this.draw();
      window.requestAnimationFrame(tick);
    };
    window.requestAnimationFrame(tick);
  }

  stop(): void {
    this.running = false;
  }

  /** The extent worth showing (map frame): the map and the world, else 1 m around the start. */
  contentBounds(): { minX: number; minY: number; maxX: number; maxY: number } {
    const boxes = [];
    const tiles = this.model.tiles.bounds();
    if (tiles !== null) boxes.push(tiles);
    const world = this.shownWorld();
    if (world !== null) {
      const [tx, ty, th] = world.map_to_world;
      const c = Math.cos(-th);
      const s = Math.sin(-th);
      const w = world.width_px * world.resolution_m;
      const h = world.height_px * world.resolution_m;
      const xs: number[] = [];
      const ys: number[] = [];
      for (const [wx, wy] of [
        [0, 0],
        [w, 0],
        [0, h],
        [w, h],
      ] as const) {
        const dx = world.origin[0] + wx - tx;
        const dy = world.origin[1] + wy - ty;
        xs.push(c * dx - s * dy);
        ys.push(s * dx + c * dy);
      }
      boxes.push({ minX: Math.min(...xs), minY: Math.min(...ys), maxX: Math.max(...xs), maxY: Math.max(...ys) });
    }
    if (boxes.length === 0) return { minX: -0.5, minY: -0.5, maxX: 0.5, maxY: 0.5 };
    return {
      minX: Math.min(...boxes.map((b) => b.minX)),
      minY: Math.min(...boxes.map((b) => b.minY)),
      maxX: Math.max(...boxes.map((b) => b.maxX)),
      maxY: Math.max(...boxes.map((b) => b.maxY)),
    };
  }

  /** Whether the content has grown past the edges of the canvas. */
  private outgrown(): boolean {
    const content = this.toDisplayBounds(this.contentBounds());
    const shown = this.view.visibleBounds();
    return content.minX < shown.minX || content.minY < shown.minY || content.maxX > shown.maxX || content.maxY > shown.maxY;
  }

  fit(): void {
    this.updateRotation();
    this.view.fit(this.toDisplayBounds(this.contentBounds()));
    this.invalidate();
  }

  /** Quarter turns of the display rotation for a map heading θ in the world. */
  static quarterTurnsOf(theta: number): number {
    return ((Math.round(theta / (Math.PI / 2)) % 4) + 4) % 4;
  }

  private rotation(): { c: number; s: number } {
    const cs = [
      [1, 0],
      [0, 1],
      [-1, 0],
      [0, -1],
    ][this.quarterTurns] as [number, number];
    return { c: cs[0], s: cs[1] };
  }

  private updateRotation(): void {
    const world = this.shownWorld();
    const turns = world === null ? 0 : Renderer.quarterTurnsOf(world.map_to_world[2]);
    if (turns !== this.quarterTurns) {
      this.quarterTurns = turns;
      this.view.userMoved = false;
      this.model.fresh = true; // refit in the new orientation
    }
    const { c, s } = this.rotation();
    const k = this.view.scale;
    this.m = { a: k * c, b: -k * s, c: -k * s, d: -k * c, e: this.view.offsetX, f: this.view.offsetY };
  }

  /** A rectangle of the map frame as the rectangle it covers in the display frame. */
  private toDisplayBounds(b: { minX: number; minY: number; maxX: number; maxY: number }) {
    const { c, s } = this.rotation();
    const xs = [b.minX, b.maxX].flatMap((x) => [b.minY, b.maxY].map((y) => c * x - s * y));
    const ys = [b.minX, b.maxX].flatMap((x) => [b.minY, b.maxY].map((y) => s * x + c * y));
    return { minX: Math.min(...xs), minY: Math.min(...ys), maxX: Math.max(...xs), maxY: Math.max(...ys) };
  }

  /** A point of the SLAM map frame (metres) on the canvas (CSS pixels). */
  mapToScreen(p: { x: number; y: number }): { x: number; y: number } {
    const { c, s } = this.rotation();
    return this.view.toScreen({ x: c * p.x - s * p.y, y: s * p.x + c * p.y });
  }

  /** A canvas point (CSS pixels) in the SLAM map frame (metres). */
  screenToMap(p: { x: number; y: number }): { x: number; y: number } {
    const d = this.view.toWorld(p);
    const { c, s } = this.rotation();
    return { x: c * d.x + s * d.y, y: -s * d.x + c * d.y };
  }

  /** The world drawn under the map: the session's, or the picked world while none is shown. */
  shownWorld(): WorldPlacement | null {
    return this.model.world ?? (this.model.sessionId === null ? this.preview : null);
  }

  /** Points of the planned path to the goal in the last drawn frame (0: none drawn). */
  get goalPathPoints(): number {
    return this.goalLayer.pathPoints;
  }

  /** Frames drawn with a planned path to a goal. */
  get goalPathsDrawn(): number {
    return this.goalLayer.pathsDrawn;
  }

  draw(): void {
    const started = performance.now();
    const ctx = this.context;
    const view = this.view;
    this.needsDraw = false;
    this.model.dirty = false;
    this.updateRotation();
    // fit a new map once, and again whenever it grows past the edges, until the user moves
    if ((this.model.fresh || this.outgrown()) && !view.userMoved) {
      view.fit(this.toDisplayBounds(this.contentBounds()));
      this.updateRotation();
    }
    this.model.fresh = false;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.fillStyle = BACKGROUND;
    ctx.fillRect(0, 0, view.width, view.height);
    const scene: MapScene = {
      session: this.model,
      world: this.shownWorld(),
      previewStart: this.previewStart,
      toggles: this.layers,
      linkLost: this.linkLost,
      scrub: this.scrub,
    };
    const layerView: LayerView = {
      width: view.width,
      height: view.height,
      scale: view.scale,
      dpr: this.dpr,
      m: this.m,
      quarterTurns: this.quarterTurns,
      redraw: () => this.invalidate(),
    };
    for (const layer of this.stack) {
      if (!layer.visible(scene)) continue;
      ctx.save();
      layer.draw(ctx, scene, layerView);
      ctx.restore();
    }
    this.framesDrawn += 1;
    const took = performance.now() - started;
    this.lastDrawMs = took;
    this.drawMs = this.framesDrawn === 1 ? took : 0.9 * this.drawMs + 0.1 * took;
    this.onDrawn?.();
  }

  /** The canvas as a rectangle of the map frame (for culling tiles). */
  private screenRectInMap(): { minX: number; minY: number; maxX: number; maxY: number } {
    const corners = [
      this.screenToMap({ x: 0, y: 0 }),
      this.screenToMap({ x: this.view.width, y: 0 }),
      this.screenToMap({ x: 0, y: this.view.height }),
      this.screenToMap({ x: this.view.width, y: this.view.height }),
    ];
    const xs = corners.map((p) => p.x);
    const ys = corners.map((p) => p.y);
    return { minX: Math.min(...xs), minY: Math.min(...ys), maxX: Math.max(...xs), maxY: Math.max(...ys) };
  }
}
