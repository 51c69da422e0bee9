/**
 * Draws the session on the map canvas, in requestAnimationFrame and only when something changed:
 * the true world (simulator, optional) under the map tiles (grey unknown, white free, black
 * occupied; cached bitmaps from the tile cache), the true and estimated trajectories, the
 * current scan's rays, the particle cloud coloured and sized by weight, the robot with its
 * heading (and its true pose as a ghost), the go-to goal with its planned path while the robot
 * drives there, and a scale bar in metres.
 */

import type { SessionModel } from "./model";
import type { WorldPlacement } from "./protocol";
import { scaleBar, View } from "./view";

export interface Layers {
  world: boolean;
  truth: boolean;
  odometry: boolean;
  particles: boolean;
  scan: boolean;
  trajectory: boolean;
}

export const ROBOT_RADIUS_M = 0.07;
/** Milliseconds a frame may spend repainting changed blocks; a huge snapshot takes a few frames. */
export const PAINT_BUDGET_MS = 6; // the virtual EV3's footprint (backend RobotGeometry)

const COLOURS = {
  background: "#c9ced6", // unknown
  truthPath: "#15803d",
  odometryPath: "#0e7490",
  path: "#c8102e",
  ray: "rgba(234, 88, 12, 0.55)",
  hit: "#ea580c",
  robot: "#c8102e",
  robotEdge: "#ffffff",
  ghost: "#15803d",
  goal: "#6d28d9",
  goalHalo: "rgba(255, 255, 255, 0.9)",
};

/** Low to high weight: light blue to deep magenta, readable on white, grey and black cells. */
export const WEIGHT_COLOURS = [
  "#7dd3fc",
  "#38bdf8",
  "#0ea5e9",
  "#6366f1",
  "#8b5cf6",
  "#a855f7",
  "#c026d3",
  "#db2777",
];

/** The bucket (0…7) a particle's weight falls in, relative to the heaviest particle. */
export function weightBucket(weight: number, maxWeight: number): number {
  if (!(maxWeight > 0) || !(weight > 0)) return 0;
  const bucket = Math.floor((weight / maxWeight) * WEIGHT_COLOURS.length);
  return Math.min(WEIGHT_COLOURS.length - 1, Math.max(0, bucket));
}

/** The world image with walls in slate blue and free space light, ready to draw under the map. */
async function loadWorldImage(url: string): Promise<HTMLCanvasElement> {
  const image = new Image();
  image.decoding = "async";
  image.src = url;
  await image.decode();
  const canvas = document.createElement("canvas");
  canvas.width = image.naturalWidth;
  canvas.height = image.naturalHeight;
  const context = canvas.getContext("2d", { willReadFrequently: true });
  if (context === null) throw new Error("no 2D context for the world image");
  context.drawImage(image, 0, 0);
  const pixels = context.getImageData(0, 0, canvas.width, canvas.height);
  const d = pixels.data;
  for (let i = 0; i < d.length; i += 4) {
    const wall = (d[i] as number) + (d[i + 1] as number) + (d[i + 2] as number) < 3 * 128;
    d[i] = wall ? 37 : 255;
    d[i + 1] = wall ? 64 : 255;
    d[i + 2] = wall ? 160 : 255;
    d[i + 3] = wall ? 255 : 150;
  }
  context.putImageData(pixels, 0, 0);
  return canvas;
}

export class Renderer {
  readonly view = new View();
  readonly layers: Layers = {
    world: true,
    truth: true,
    odometry: false,
    particles: true,
    scan: true,
    trajectory: true,
  };
  framesDrawn = 0;
  /** Points of the planned path to the goal in the last drawn frame (0: none drawn). */
  goalPathPoints = 0;
  /** Frames drawn with a planned path to a goal. */
  goalPathsDrawn = 0;
  /** Milliseconds the last draws took (a moving average). */
  drawMs = 0;
  /** Milliseconds the last draw took. */
  lastDrawMs = 0;
  private readonly context: CanvasRenderingContext2D;
  private dpr = 1;
  private needsDraw = true;
  private running = false;
  private worldImage: { url: string; image: HTMLCanvasElement | null } | null = null;
  /** A world to show before any session exists: the selected world, in the world frame. */
  preview: WorldPlacement | null = null;
  /** Where the robot of the preview starts (the preview's map frame). */
  previewStart: [number, number, number] = [0, 0, 0];
  /** Called after each drawn frame (the stats panel hooks in here). */
  onDrawn: (() => void) | null = null;
  /**
   * The map frame → screen affine (x' = a·x + c·y + e, y' = b·x + d·y + f, CSS pixels): the view's
   * pan and zoom after the display rotation, which turns the map frame by the multiple of 90°
   * closest to the map's heading in the world, so a simulated maze looks as in its thumbnail.
   */
  private m = { a: 1, b: 0, c: 0, d: -1, e: 0, f: 0 };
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
    const world = this.model.world ?? (this.model.sessionId === null ? this.preview : null);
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
    const world = this.model.world ?? (this.model.sessionId === null ? this.preview : null);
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

  draw(): void {
    const started = performance.now();
    const ctx = this.context;
    const model = this.model;
    const view = this.view;
    this.needsDraw = false;
    model.dirty = false;
    this.updateRotation();
    // fit a new map once, and again whenever it grows past the edges, until the user moves
    if ((model.fresh || this.outgrown()) && !view.userMoved) {
      view.fit(this.toDisplayBounds(this.contentBounds()));
      this.updateRotation();
    }
    model.fresh = false;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.imageSmoothingEnabled = false;
    ctx.fillStyle = COLOURS.background;
    ctx.fillRect(0, 0, view.width, view.height);

    const world = model.world ?? (model.sessionId === null ? this.preview : null);
    const hasMap = model.tiles.size > 0;
    if (world !== null && (this.layers.world || !hasMap)) this.drawWorld(world);

    ctx.globalAlpha = world !== null && this.layers.world ? 0.78 : 1;
    this.drawTiles();
    ctx.globalAlpha = 1;

    if (this.layers.truth) this.drawPath(model.truthPath.points, model.truthPath.length, COLOURS.truthPath, [6, 4]);
    if (this.layers.odometry) this.drawPath(model.odometryPath.points, model.odometryPath.length, COLOURS.odometryPath, [2, 3]);
    if (this.layers.trajectory) this.drawPath(model.trajectory.points, model.trajectory.length, COLOURS.path, []);
    if (this.layers.scan) this.drawScan();
    if (this.layers.particles) this.drawParticles();
    if (this.layers.truth && model.truth !== null) this.drawRobot(model.truth, true);
    if (model.pose !== null) this.drawRobot(model.pose, false);
    else if (world !== null && model.sessionId === null) this.drawRobot(this.previewStart, false);
    this.drawGoal();
    this.drawScaleBar();

    this.framesDrawn += 1;
    const took = performance.now() - started;
    this.lastDrawMs = took;
    this.drawMs = this.framesDrawn === 1 ? took : 0.9 * this.drawMs + 0.1 * took;
    this.onDrawn?.();
  }

  private drawWorld(world: WorldPlacement): void {
    if (this.worldImage?.url !== world.image_url) {
      const entry: { url: string; image: HTMLCanvasElement | null } = { url: world.image_url, image: null };
      this.worldImage = entry;
      loadWorldImage(world.image_url)
        .then((image) => {
          entry.image = image;
          this.invalidate();
        })
        .catch((error: unknown) => console.warn(`the world image did not load: ${String(error)}`));
    }
    const image = this.worldImage.image;
    if (image === null) return;
    const ctx = this.context;
    const [tx, ty, th] = world.map_to_world;
    const c = Math.cos(th);
    const s = Math.sin(th);
    const res = world.resolution_m;
    ctx.save();
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    const m = this.m;
    ctx.transform(m.a, m.b, m.c, m.d, m.e, m.f);
    // world → map: rotate by −θ after moving the map origin to 0
    ctx.transform(c, -s, s, c, -(c * tx + s * ty), s * tx - c * ty);
    // image pixels (rows down) → world metres (y up)
    ctx.transform(res, 0, 0, -res, world.origin[0], world.origin[1] + res * world.height_px);
    ctx.drawImage(image, 0, 0);
    ctx.restore();
  }

  private drawTiles(): void {
    const ctx = this.context;
    const m = this.m;
    const tiles = this.model.tiles;
    const turns = this.quarterTurns;
    const visible = this.screenRectInMap();
    let paintMs = 0;
    for (const block of tiles.visible(visible)) {
      // repaint changed blocks for at most PAINT_BUDGET_MS a frame; the rest next frame
      let image: CanvasImageSource | null;
      if (block.paintedVersion !== block.version && paintMs < PAINT_BUDGET_MS) {
        const before = performance.now();
        image = tiles.bitmap(block, true);
        paintMs += performance.now() - before;
      } else {
        image = tiles.bitmap(block, false);
      }
      if (block.paintedVersion !== block.version) this.needsDraw = true;
      if (image === null) continue;
      const { x0, y0, side } = tiles.blockRect(block);
      // the block's corners on the screen, rounded the same way for neighbours: no seams
      const ax = Math.round(m.a * x0 + m.c * y0 + m.e);
      const ay = Math.round(m.b * x0 + m.d * y0 + m.f);
      const bx = Math.round(m.a * (x0 + side) + m.c * (y0 + side) + m.e);
      const by = Math.round(m.b * (x0 + side) + m.d * (y0 + side) + m.f);
      const left = Math.min(ax, bx);
      const top = Math.min(ay, by);
      const w = Math.abs(bx - ax);
      const h = Math.abs(by - ay);
      if (turns === 0) {
        ctx.drawImage(image, left, top, w, h);
        continue;
      }
      ctx.save();
      ctx.translate(left + w / 2, top + h / 2);
      ctx.rotate((-turns * Math.PI) / 2);
      const odd = turns % 2 === 1;
      const iw = odd ? h : w;
      const ih = odd ? w : h;
      ctx.drawImage(image, -iw / 2, -ih / 2, iw, ih);
      ctx.restore();
    }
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

  private drawPath(points: Float64Array, count: number, colour: string, dash: number[]): void {
    if (count < 2) return;
    const ctx = this.context;
    const m = this.m;
    ctx.beginPath();
    // points closer than a pixel to the last one drawn add nothing: a 100,000-step path
    // zoomed out is a few thousand segments
    let lastX = 0;
    let lastY = 0;
    for (let i = 0; i < count; i += 1) {
      const x = points[2 * i] as number;
      const y = points[2 * i + 1] as number;
      const sx = m.a * x + m.c * y + m.e;
      const sy = m.b * x + m.d * y + m.f;
      if (i === 0) {
        ctx.moveTo(sx, sy);
      } else if (i === count - 1 || Math.abs(sx - lastX) + Math.abs(sy - lastY) >= 1) {
        ctx.lineTo(sx, sy);
      } else {
        continue;
      }
      lastX = sx;
      lastY = sy;
    }
    ctx.setLineDash(dash);
    ctx.lineWidth = 2;
    ctx.lineJoin = "round";
    ctx.strokeStyle = colour;
    ctx.stroke();
    ctx.setLineDash([]);
  }

  private drawScan(): void {
    const pose = this.model.pose;
    const scan = this.model.scan;
    if (pose === null || scan.length === 0) return;
    const ctx = this.context;
    const m = this.m;
    const ox = m.a * pose[0] + m.c * pose[1] + m.e;
    const oy = m.b * pose[0] + m.d * pose[1] + m.f;
    ctx.beginPath();
    for (let i = 0; i + 1 < scan.length; i += 2) {
      const x = scan[i] as number;
      const y = scan[i + 1] as number;
      if (Number.isNaN(x) || Number.isNaN(y)) continue;
      ctx.moveTo(ox, oy);
      ctx.lineTo(m.a * x + m.c * y + m.e, m.b * x + m.d * y + m.f);
    }
    ctx.lineWidth = 1;
    ctx.strokeStyle = COLOURS.ray;
    ctx.stroke();
    ctx.fillStyle = COLOURS.hit;
    for (let i = 0; i + 1 < scan.length; i += 2) {
      const x = scan[i] as number;
      const y = scan[i + 1] as number;
      if (Number.isNaN(x) || Number.isNaN(y)) continue;
      ctx.fillRect(m.a * x + m.c * y + m.e - 2, m.b * x + m.d * y + m.f - 2, 4, 4);
    }
  }

  private drawParticles(): void {
    const p = this.model.particles;
    const n = Math.floor(p.length / 4);
    if (n === 0) return;
    let maxWeight = 0;
    for (let i = 0; i < n; i += 1) maxWeight = Math.max(maxWeight, p[4 * i + 3] as number);
    const ctx = this.context;
    const m = this.m;
    const paths = WEIGHT_COLOURS.map(() => new Path2D());
    for (let i = 0; i < n; i += 1) {
      const bucket = weightBucket(p[4 * i + 3] as number, maxWeight);
      const size = 2 + bucket * 0.35;
      const px = p[4 * i] as number;
      const py = p[4 * i + 1] as number;
      (paths[bucket] as Path2D).rect(m.a * px + m.c * py + m.e - size / 2, m.b * px + m.d * py + m.f - size / 2, size, size);
    }
    paths.forEach((path, bucket) => {
      ctx.fillStyle = WEIGHT_COLOURS[bucket] as string;
      ctx.fill(path);
    });
  }

  private drawRobot(pose: readonly [number, number, number], ghost: boolean): void {
    const ctx = this.context;
    const m = this.m;
    const x = m.a * pose[0] + m.c * pose[1] + m.e;
    const y = m.b * pose[0] + m.d * pose[1] + m.f;
    const r = Math.max(5, ROBOT_RADIUS_M * this.view.scale);
    const ux = Math.cos(pose[2]);
    const uy = Math.sin(pose[2]);
    const hx = x + ((m.a * ux + m.c * uy) / this.view.scale) * r * 1.5;
    const hy = y + ((m.b * ux + m.d * uy) / this.view.scale) * r * 1.5;
    ctx.beginPath();
    ctx.arc(x, y, r, 0, 2 * Math.PI);
    if (ghost) {
      ctx.setLineDash([4, 3]);
      ctx.lineWidth = 2;
      ctx.strokeStyle = COLOURS.ghost;
      ctx.stroke();
      ctx.setLineDash([]);
    } else {
      ctx.fillStyle = "rgba(200, 16, 46, 0.25)";
      ctx.fill();
      ctx.lineWidth = 2;
      ctx.strokeStyle = COLOURS.robot;
      ctx.stroke();
    }
    ctx.beginPath();
    ctx.moveTo(x, y);
    ctx.lineTo(hx, hy);
    ctx.lineWidth = ghost ? 2 : 3;
    ctx.strokeStyle = ghost ? COLOURS.ghost : COLOURS.robot;
    ctx.stroke();
  }

  /** The goal being driven to, and the path planned to it (the server replans every scan). */
  private drawGoal(): void {
    const goal = this.model.goal;
    const path = this.model.goalPath;
    this.goalPathPoints = 0;
    if (goal === null || goal.status !== "driving") return;
    const ctx = this.context;
    const m = this.m;
    const count = Math.floor(path.length / 2);
    if (count >= 2) {
      ctx.beginPath();
      for (let i = 0; i < count; i += 1) {
        const x = path[2 * i] as number;
        const y = path[2 * i + 1] as number;
        const sx = m.a * x + m.c * y + m.e;
        const sy = m.b * x + m.d * y + m.f;
        if (i === 0) ctx.moveTo(sx, sy);
        else ctx.lineTo(sx, sy);
      }
      ctx.lineJoin = "round";
      ctx.lineWidth = 5;
      ctx.strokeStyle = COLOURS.goalHalo;
      ctx.stroke();
      ctx.setLineDash([7, 5]);
      ctx.lineWidth = 2.5;
      ctx.strokeStyle = COLOURS.goal;
      ctx.stroke();
      ctx.setLineDash([]);
      this.goalPathPoints = count;
      this.goalPathsDrawn += 1;
    }
    const gx = m.a * goal.x + m.c * goal.y + m.e;
    const gy = m.b * goal.x + m.d * goal.y + m.f;
    ctx.beginPath();
    ctx.arc(gx, gy, 9, 0, 2 * Math.PI);
    ctx.moveTo(gx - 13, gy);
    ctx.lineTo(gx + 13, gy);
    ctx.moveTo(gx, gy - 13);
    ctx.lineTo(gx, gy + 13);
    ctx.lineWidth = 5;
    ctx.strokeStyle = COLOURS.goalHalo;
    ctx.stroke();
    ctx.lineWidth = 2;
    ctx.strokeStyle = COLOURS.goal;
    ctx.stroke();
  }

  private drawScaleBar(): void {
    const ctx = this.context;
    const bar = scaleBar(this.view.scale, 140);
    const x = 16;
    const y = this.view.height - 22;
    ctx.font = "12px system-ui, sans-serif";
    const labelWidth = ctx.measureText(bar.label).width;
    ctx.fillStyle = "rgba(255, 255, 255, 0.85)";
    ctx.fillRect(x - 8, y - 24, Math.max(bar.pixels, labelWidth) + 16, 34);
    ctx.fillStyle = "#1d2330";
    ctx.fillRect(x, y, bar.pixels, 3);
    ctx.fillRect(x, y - 6, 2, 9);
    ctx.fillRect(x + bar.pixels - 2, y - 6, 2, 9);
    ctx.textBaseline = "bottom";
    ctx.fillText(bar.label, x + Math.max(0, (bar.pixels - labelWidth) / 2), y - 6);
  }
}
