/**
 * The true world (simulator) under the map: the world image with walls in slate blue and free
 * space light, placed by the session's map → world transform. Always drawn while there is no
 * map yet, so a picked world shows before a run.
 */

import type { WorldPlacement } from "../protocol";
import type { Layer, LayerView, MapScene } from "./layer";

/** The world image recoloured, ready to draw under the map. */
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
  recolourWorld(pixels.data);
  context.putImageData(pixels, 0, 0);
  return canvas;
}

/** Walls (dark pixels) slate blue and opaque, free space white and see-through, in place. */
export function recolourWorld(d: Uint8ClampedArray): void {
  for (let i = 0; i < d.length; i += 4) {
    const wall = (d[i] as number) + (d[i + 1] as number) + (d[i + 2] as number) < 3 * 128;
    d[i] = wall ? 37 : 255;
    d[i + 1] = wall ? 64 : 255;
    d[i + 2] = wall ? 160 : 255;
    d[i + 3] = wall ? 255 : 150;
  }
}

export class WorldLayer implements Layer {
  readonly name = "world";
  private loaded: { url: string; image: CanvasImageSource | null } | null = null;

  constructor(private readonly load: (url: string) => Promise<CanvasImageSource> = loadWorldImage) {}

  visible(model: MapScene): boolean {
    return model.world !== null && (model.toggles.world || model.session.tiles.size === 0);
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const world = model.world as WorldPlacement;
    if (this.loaded?.url !== world.image_url) {
      const entry: { url: string; image: CanvasImageSource | null } = { url: world.image_url, image: null };
      this.loaded = entry;
      this.load(world.image_url)
        .then((image) => {
          entry.image = image;
          view.redraw();
        })
        .catch((error: unknown) => console.warn(`the world image did not load: ${String(error)}`));
    }
    const image = this.loaded.image;
    if (image === null) return;
    const [tx, ty, th] = world.map_to_world;
    const c = Math.cos(th);
    const s = Math.sin(th);
    const res = world.resolution_m;
    const m = view.m;
    ctx.save();
    ctx.transform(m.a, m.b, m.c, m.d, m.e, m.f);
    // world → map: rotate by −θ after moving the map origin to 0
    ctx.transform(c, -s, s, c, -(c * tx + s * ty), s * tx - c * ty);
    // image pixels (rows down) → world metres (y up)
    ctx.transform(res, 0, 0, -res, world.origin[0], world.origin[1] + res * world.height_px);
    ctx.drawImage(image, 0, 0);
    ctx.restore();
  }
}
