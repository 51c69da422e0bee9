/**
 * The particle cloud, each particle a square coloured and sized by its weight relative to the
 * heaviest: light blue (light) to deep magenta (heavy), readable on white, grey and black cells.
 * One path per weight bucket, so eight fills draw any number of particles.
 */

import type { Layer, LayerView, MapScene } from "./layer";

export const WEIGHT_COLOURS = ["#7dd3fc", "#38bdf8", "#0ea5e9", "#6366f1", "#8b5cf6", "#a855f7", "#c026d3", "#db2777"];

/** The bucket (0…7) a particle's weight falls in, relative to the heaviest particle. */
export function weightBucket(weight: number, maxWeight: number): number {
  if (!(maxWeight > 0) || !(weight > 0)) return 0;
  const bucket = Math.floor((weight / maxWeight) * WEIGHT_COLOURS.length);
  return Math.min(WEIGHT_COLOURS.length - 1, Math.max(0, bucket));
}

export class ParticlesLayer implements Layer {
  readonly name = "particles";

  visible(model: MapScene): boolean {
    // the cloud is the latest step's: not drawn at an earlier one
    return model.toggles.particles && model.session.particles.length >= 4 && model.scrub === null;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const p = model.session.particles;
    const n = Math.floor(p.length / 4);
    let maxWeight = 0;
    for (let i = 0; i < n; i += 1) maxWeight = Math.max(maxWeight, p[4 * i + 3] as number);
    const buckets: number[][] = WEIGHT_COLOURS.map(() => []);
    for (let i = 0; i < n; i += 1) (buckets[weightBucket(p[4 * i + 3] as number, maxWeight)] as number[]).push(i);
    const m = view.m;
    buckets.forEach((members, bucket) => {
      if (members.length === 0) return;
      const size = 2 + bucket * 0.35;
      ctx.beginPath();
      for (const i of members) {
        const px = p[4 * i] as number;
        const py = p[4 * i + 1] as number;
        ctx.rect(m.a * px + m.c * py + m.e - size / 2, m.b * px + m.d * py + m.f - size / 2, size, size);
      }
      ctx.fillStyle = WEIGHT_COLOURS[bucket] as string;
      ctx.fill();
    });
  }
}
