/**
 * The measuring tool's arithmetic: the distance and the bearing between two points of the map
 * frame, and the words shown for them and for a copied coordinate. Pure: unit-tested.
 */

import type { Point } from "./view";

export interface Measurement {
  distance_m: number;
  /** The bearing from the first point to the second, degrees counter-clockwise from +x (−180…180]. */
  bearing_deg: number;
  dx_m: number;
  dy_m: number;
}

export function measure(from: Point, to: Point): Measurement {
  const dx = to.x - from.x;
  const dy = to.y - from.y;
  let bearing = (Math.atan2(dy, dx) * 180) / Math.PI;
  if (bearing === -180) bearing = 180;
  return { distance_m: Math.hypot(dx, dy), bearing_deg: bearing, dx_m: dx, dy_m: dy };
}

/** "1.234 m at 45.0°": centimetre-level readings as a student checks a wall. */
export function describeMeasurement(m: Measurement): string {
  return `${m.distance_m.toFixed(3)} m at ${m.bearing_deg.toFixed(1)}° (Δx ${m.dx_m.toFixed(3)} m, Δy ${m.dy_m.toFixed(3)} m)`;
}

/** A point as it is copied: "x, y" in metres with millimetres, ready to paste into a go_to call. */
export function coordinateText(p: Point): string {
  return `${p.x.toFixed(3)}, ${p.y.toFixed(3)}`;
}

/**
 * The tool's clicks: the first sets `from`, the second `to`, a third starts a new measurement.
 */
export class MeasureTool {
  from: Point | null = null;
  to: Point | null = null;

  click(p: Point): void {
    if (this.from === null || this.to !== null) {
      this.from = p;
      this.to = null;
    } else {
      this.to = p;
    }
  }

  clear(): void {
    this.from = null;
    this.to = null;
  }

  result(): Measurement | null {
    return this.from !== null && this.to !== null ? measure(this.from, this.to) : null;
  }
}
