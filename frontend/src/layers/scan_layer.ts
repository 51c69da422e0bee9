/** The current scan: a ray from the robot to each hit, and the hits as small squares. */

import type { Layer, LayerView, MapScene } from "./layer";

const RAY = "rgba(234, 88, 12, 0.55)";
const HIT = "#ea580c";

export class ScanLayer implements Layer {
  readonly name = "scan";

  visible(model: MapScene): boolean {
    return model.toggles.scan && model.session.pose !== null && model.session.scan.length > 0 && model.scrub === null;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const pose = model.session.pose as [number, number, number];
    const scan = model.session.scan;
    const m = view.m;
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
    ctx.strokeStyle = RAY;
    ctx.stroke();
    ctx.fillStyle = HIT;
    for (let i = 0; i + 1 < scan.length; i += 2) {
      const x = scan[i] as number;
      const y = scan[i + 1] as number;
      if (Number.isNaN(x) || Number.isNaN(y)) continue;
      ctx.fillRect(m.a * x + m.c * y + m.e - 2, m.b * x + m.d * y + m.f - 2, 4, 4);
    }
  }
}
