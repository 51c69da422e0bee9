/**
 * A path of the robot as a polyline: the estimated trajectory, the true path (simulator) or
 * dead reckoning, each an instance with its colour, dash and toggle. Points closer than a pixel
 * to the last one drawn add nothing, so a 100,000-step path zoomed out is a few thousand segments.
 */

import { Polyline } from "../model";
import type { Layer, LayerToggles, LayerView, MapScene } from "./layer";

export class PathLayer implements Layer {
  constructor(
    readonly name: string,
    private readonly toggle: keyof LayerToggles,
    private readonly path: (model: MapScene) => Polyline,
    private readonly colour: string,
    private readonly dash: number[],
  ) {}

  visible(model: MapScene): boolean {
    return model.toggles[this.toggle] && this.path(model).length >= 2;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const { points, length: count } = this.path(model);
    const m = view.m;
    ctx.beginPath();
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
    ctx.setLineDash(this.dash);
    ctx.lineWidth = 2;
    ctx.lineJoin = "round";
    ctx.strokeStyle = this.colour;
    ctx.stroke();
    ctx.setLineDash([]);
  }
}

/** No path: dead reckoning is not kept per step, so a scrubbed step shows none. */
const NONE = new Polyline();

// At a step picked on the time slider, the paths up to that step.
export const truthPathLayer = new PathLayer("truth-path", "truth", (m) => m.scrub?.truthPath ?? m.session.truthPath, "#15803d", [6, 4]);
export const odometryPathLayer = new PathLayer("odometry-path", "odometry", (m) => (m.scrub ? NONE : m.session.odometryPath), "#0e7490", [2, 3]);
export const trajectoryLayer = new PathLayer("trajectory", "trajectory", (m) => m.scrub?.trajectory ?? m.session.trajectory, "#c8102e", []);
