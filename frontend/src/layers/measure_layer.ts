/** The measuring tool's points and the line between them, labelled with distance and bearing. */

import { measure, type MeasureTool } from "../measure";
import { formatLength } from "../view";
import type { Layer, LayerView, MapScene } from "./layer";

const INK = "#0f766e";
const HALO = "rgba(255, 255, 255, 0.9)";

export class MeasureLayer implements Layer {
  readonly name = "measure";

  constructor(private readonly tool: MeasureTool) {}

  visible(_model: MapScene): boolean {
    return this.tool.from !== null;
  }

  draw(ctx: CanvasRenderingContext2D, _model: MapScene, view: LayerView): void {
    const { from, to } = this.tool;
    if (from === null) return;
    const m = view.m;
    const ax = m.a * from.x + m.c * from.y + m.e;
    const ay = m.b * from.x + m.d * from.y + m.f;
    ctx.beginPath();
    ctx.arc(ax, ay, 4, 0, 2 * Math.PI);
    if (to !== null) {
      const bx = m.a * to.x + m.c * to.y + m.e;
      const by = m.b * to.x + m.d * to.y + m.f;
      ctx.moveTo(ax, ay);
      ctx.lineTo(bx, by);
      ctx.moveTo(bx + 4, by);
      ctx.arc(bx, by, 4, 0, 2 * Math.PI);
      const result = measure(from, to);
      const label = `${formatLength(result.distance_m)} · ${result.bearing_deg.toFixed(1)}°`;
      ctx.font = "12px system-ui, sans-serif";
      const width = ctx.measureText(label).width;
      const lx = (ax + bx) / 2 + 8;
      const ly = (ay + by) / 2 - 8;
      ctx.fillStyle = HALO;
      ctx.fillRect(lx - 4, ly - 14, width + 8, 18);
      ctx.fillStyle = INK;
      ctx.textBaseline = "bottom";
      ctx.fillText(label, lx, ly + 2);
    }
    ctx.lineWidth = 4;
    ctx.strokeStyle = HALO;
    ctx.stroke();
    ctx.lineWidth = 2;
    ctx.strokeStyle = INK;
    ctx.stroke();
  }
}
