/**
 * The pan/zoom transform between the map frame (metres, y up) and the canvas (CSS pixels,
 * y down): screen = (offsetX + scale·x, offsetY − scale·y). Pure: no DOM, unit-tested.
 */

import type { Bounds } from "./tile_cache";

export interface Point {
  x: number;
  y: number;
}

export const MIN_SCALE = 5; // pixels per metre
export const MAX_SCALE = 20_000;

export class View {
  /** CSS pixels per metre. */
  scale = 200;
  /** Where the map origin lies on the canvas, in CSS pixels. */
  offsetX = 0;
  offsetY = 0;
  width = 1;
  height = 1;
  /** Set by every pan or zoom the user makes; a fit clears it. */
  userMoved = false;

  resize(width: number, height: number): void {
    // keep the centre where it was
    const centre = this.toWorld({ x: this.width / 2, y: this.height / 2 });
    this.width = Math.max(1, width);
    this.height = Math.max(1, height);
    this.centreOn(centre);
  }

  toScreen(p: Point): Point {
    return { x: this.offsetX + this.scale * p.x, y: this.offsetY - this.scale * p.y };
  }

  toWorld(p: Point): Point {
    return { x: (p.x - this.offsetX) / this.scale, y: (this.offsetY - p.y) / this.scale };
  }

  centreOn(p: Point): void {
    this.offsetX = this.width / 2 - this.scale * p.x;
    this.offsetY = this.height / 2 + this.scale * p.y;
  }

  panBy(dx: number, dy: number): void {
    this.offsetX += dx;
    this.offsetY += dy;
    this.userMoved = true;
  }

  /** Zoom by `factor` keeping the world point under `anchor` (screen) where it is. */
  zoomAt(anchor: Point, factor: number): void {
    const before = this.toWorld(anchor);
    this.scale = Math.min(MAX_SCALE, Math.max(MIN_SCALE, this.scale * factor));
    this.offsetX = anchor.x - this.scale * before.x;
    this.offsetY = anchor.y + this.scale * before.y;
    this.userMoved = true;
  }

  /** Show the whole rectangle (metres), centred, with `marginPx` free around it. */
  fit(bounds: Bounds, marginPx = 24): void {
    const w = Math.max(bounds.maxX - bounds.minX, 1e-3);
    const h = Math.max(bounds.maxY - bounds.minY, 1e-3);
    const sx = (this.width - 2 * marginPx) / w;
    const sy = (this.height - 2 * marginPx) / h;
    this.scale = Math.min(MAX_SCALE, Math.max(MIN_SCALE, Math.min(sx, sy)));
    this.centreOn({ x: (bounds.minX + bounds.maxX) / 2, y: (bounds.minY + bounds.maxY) / 2 });
    this.userMoved = false;
  }

  /** The part of the map frame the canvas shows. */
  visibleBounds(): Bounds {
    const a = this.toWorld({ x: 0, y: this.height });
    const b = this.toWorld({ x: this.width, y: 0 });
    return { minX: a.x, minY: a.y, maxX: b.x, maxY: b.y };
  }

  /** The canvas transform (a, b, c, d, e, f) that draws map-frame metres. */
  matrix(): [number, number, number, number, number, number] {
    return [this.scale, 0, 0, -this.scale, this.offsetX, this.offsetY];
  }
}

export interface ScaleBar {
  metres: number;
  pixels: number;
  label: string;
}

/** A 1-2-5 length in metres whose bar is at most `maxPixels` long at `scale` px/m. */
export function scaleBar(scale: number, maxPixels = 120): ScaleBar {
  const most = maxPixels / scale;
  const power = 10 ** Math.floor(Math.log10(most));
  let metres = power;
  for (const step of [5, 2, 1]) {
    if (step * power <= most) {
      metres = step * power;
      break;
    }
  }
  return { metres, pixels: metres * scale, label: formatLength(metres) };
}

/** A length in words a student reads at a glance: 5 mm, 2 cm, 50 cm, 1 m, 20 m. */
export function formatLength(metres: number): string {
  const round = (v: number): string => String(Number(v.toPrecision(3)));
  if (metres < 0.01) return `${round(metres * 1000)} mm`;
  if (metres < 1) return `${round(metres * 100)} cm`;
  if (metres < 1000) return `${round(metres)} m`;
  return `${round(metres / 1000)} km`;
}

/** Cursor coordinates as shown under the map. */
export function formatPoint(p: Point): string {
  return `x ${p.x.toFixed(3)} m, y ${p.y.toFixed(3)} m`;
}
