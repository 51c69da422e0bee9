/** A scene and a view for drawing one layer alone: the identity-like map → screen transform. */

import type { LayerToggles, LayerView, MapScene } from "../../src/layers/layer";
import type { WorldPlacement } from "../../src/protocol";
import { SessionModel } from "../../src/model";
import type { TileSurface } from "../../src/tile_cache";

export const surfaces = (): TileSurface => ({ image: {} as CanvasImageSource, put: () => undefined });

export const ALL_ON: LayerToggles = { world: true, truth: true, odometry: true, particles: true, scan: true, trajectory: true };

export function sceneOf(overrides: Partial<MapScene> = {}): MapScene & { session: SessionModel } {
  return {
    session: new SessionModel(surfaces),
    world: null,
    previewStart: null,
    toggles: ALL_ON,
    linkLost: false,
    scrub: null,
    ...overrides,
  } as MapScene & { session: SessionModel };
}

/** 100 px per metre, y up, origin at (50, 450): map (1, 2) is screen (150, 250). */
export function viewOf(redraws: { count: number } = { count: 0 }): LayerView {
  return {
    width: 800,
    height: 500,
    scale: 100,
    dpr: 1,
    m: { a: 100, b: 0, c: 0, d: -100, e: 50, f: 450 },
    quarterTurns: 0,
    redraw: () => {
      redraws.count += 1;
    },
  };
}

/** A 10 × 10 px world at 1 cm/px, in the map frame. */
export const WORLD: WorldPlacement = {
  id: "w",
  image_url: "/w.png",
  resolution_m: 0.01,
  origin: [0, 0],
  width_px: 10,
  height_px: 10,
  map_to_world: [0, 0, 0],
};
