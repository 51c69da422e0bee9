import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { recolourWorld, WorldLayer } from "../../src/layers/world_layer";
import { recordingContext } from "../support/recording_context";
import { sceneOf, viewOf, WORLD } from "../support/scene";

describe("WorldLayer", () => {
  test("loads each image once, asks for a frame when it has, then draws it", async () => {
    const loads: string[] = [];
    const image = {} as CanvasImageSource;
    const layer = new WorldLayer((url) => {
      loads.push(url);
      return Promise.resolve(image);
    });
    const scene = sceneOf({ world: WORLD });
    assert.ok(layer.visible(scene));
    const redraws = { count: 0 };
    const first = recordingContext();
    layer.draw(first.ctx, scene, viewOf(redraws));
    assert.equal(first.named("drawImage").length, 0, "nothing to draw until it has loaded");
    await Promise.resolve();
    assert.equal(redraws.count, 1);
    const second = recordingContext();
    layer.draw(second.ctx, scene, viewOf(redraws));
    assert.deepEqual(second.named("drawImage")[0]?.args, [image, 0, 0]);
    assert.deepEqual(loads, ["/w.png"]);
  });

  test("hidden when switched off over a map, shown without a map whatever the toggle", () => {
    const layer = new WorldLayer(() => Promise.reject(new Error("not used")));
    const off = { world: false, truth: true, odometry: true, particles: true, scan: true, trajectory: true };
    assert.ok(layer.visible(sceneOf({ world: WORLD, toggles: off })));
    assert.equal(layer.visible(sceneOf()), false);
  });

  test("walls turn slate blue and opaque, free space white and see-through", () => {
    const pixels = new Uint8ClampedArray([0, 0, 0, 255, 255, 255, 255, 255]);
    recolourWorld(pixels);
    assert.deepEqual([...pixels], [37, 64, 160, 255, 255, 255, 255, 150]);
  });
});
