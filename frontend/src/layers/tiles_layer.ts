/**
 * The occupancy map: the tile cache's blocks (grey unknown, white free, black occupied) as
 * cached bitmaps, see-through over the world when the world is shown. Changed blocks are
 * repainted for at most PAINT_BUDGET_MS a frame, so a huge snapshot takes a few frames
 * instead of freezing one.
 */

import type { Bounds } from "../tile_cache";
import type { Layer, LayerView, MapScene } from "./layer";

/** Milliseconds a frame may spend repainting changed blocks. */
export const PAINT_BUDGET_MS = 6;
/** How opaque the map is over a shown world. */
export const MAP_ALPHA_OVER_WORLD = 0.78;

export class TilesLayer implements Layer {
  readonly name = "tiles";

  /** `shown`: the part of the map frame on the canvas (for culling). */
  constructor(private readonly shown: () => Bounds) {}

  visible(model: MapScene): boolean {
    return model.session.tiles.size > 0;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const m = view.m;
    const tiles = model.session.tiles;
    const turns = view.quarterTurns;
    let paintMs = 0;
    ctx.save();
    ctx.imageSmoothingEnabled = false;
    ctx.globalAlpha = model.world !== null && model.toggles.world ? MAP_ALPHA_OVER_WORLD : 1;
    for (const block of tiles.visible(this.shown())) {
      let image: CanvasImageSource | null;
      if (block.paintedVersion !== block.version && paintMs < PAINT_BUDGET_MS) {
        const before = performance.now();
        image = tiles.bitmap(block, true);
        paintMs += performance.now() - before;
      } else {
        image = tiles.bitmap(block, false);
      }
      if (block.paintedVersion !== block.version) view.redraw();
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
    ctx.restore();
  }
}
