/** A 1-2-5 scale bar in metres in the lower left corner, on a light plate. */

import { scaleBar } from "../view";
import type { Layer, LayerView, MapScene } from "./layer";

export class ScaleBarLayer implements Layer {
  readonly name = "scale-bar";

  visible(_model: MapScene): boolean {
    return true;
  }

  draw(ctx: CanvasRenderingContext2D, _model: MapScene, view: LayerView): void {
    const bar = scaleBar(view.scale, 140);
    const x = 16;
    const y = view.height - 22;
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
