/**
 * The go-to goal while the robot drives there: a cross in a ring, and the path planned to it
 * (the server replans every scan) as a dashed purple line on a white halo.
 */

import type { Layer, LayerView, MapScene } from "./layer";

const GOAL = "#6d28d9";
const HALO = "rgba(255, 255, 255, 0.9)";

export class GoalLayer implements Layer {
  readonly name = "goal";
  /** Points of the planned path in the last drawn frame (0: none drawn). */
  pathPoints = 0;
  /** Frames drawn with a planned path. */
  pathsDrawn = 0;

  visible(model: MapScene): boolean {
    const shown = model.session.goal?.status === "driving";
    if (!shown) this.pathPoints = 0;
    return shown;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const goal = model.session.goal as { x: number; y: number };
    const path = model.session.goalPath;
    const m = view.m;
    const count = Math.floor(path.length / 2);
    this.pathPoints = 0;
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
      ctx.strokeStyle = HALO;
      ctx.stroke();
      ctx.setLineDash([7, 5]);
      ctx.lineWidth = 2.5;
      ctx.strokeStyle = GOAL;
      ctx.stroke();
      ctx.setLineDash([]);
      this.pathPoints = count;
      this.pathsDrawn += 1;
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
    ctx.strokeStyle = HALO;
    ctx.stroke();
    ctx.lineWidth = 2;
    ctx.strokeStyle = GOAL;
    ctx.stroke();
  }
}
