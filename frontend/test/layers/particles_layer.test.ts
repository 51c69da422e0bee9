import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { ParticlesLayer, WEIGHT_COLOURS, weightBucket } from "../../src/layers/particles_layer";
import { recordingContext } from "../support/recording_context";
import { sceneOf, viewOf } from "../support/scene";

describe("weightBucket", () => {
  test("light to heavy across the eight colours; nothing heavy without weights", () => {
    assert.equal(weightBucket(0, 1), 0);
    assert.equal(weightBucket(1, 1), WEIGHT_COLOURS.length - 1);
    assert.equal(weightBucket(0.5, 1), 4);
    assert.equal(weightBucket(1, 0), 0);
    assert.equal(weightBucket(Number.NaN, 1), 0);
  });
});

describe("ParticlesLayer", () => {
  test("one fill per weight bucket used, one square per particle, heavier ones larger", () => {
    const scene = sceneOf();
    // two light particles and one heavy one
    scene.session.particles = new Float32Array([0, 0, 0, 0.1, 1, 0, 0, 0.1, 2, 0, 0, 1]);
    const layer = new ParticlesLayer();
    assert.ok(layer.visible(scene));
    const rec = recordingContext();
    layer.draw(rec.ctx, scene, viewOf());
    assert.equal(rec.named("fill").length, 2);
    const rects = rec.named("rect").map((call) => call.args as number[]);
    assert.equal(rects.length, 3);
    const heavy = rects.find((r) => Math.abs((r[0] as number) + (r[2] as number) / 2 - 250) < 1e-6);
    const light = rects.find((r) => Math.abs((r[0] as number) + (r[2] as number) / 2 - 50) < 1e-6);
    assert.ok(heavy && light && (heavy[2] as number) > (light[2] as number));
    assert.equal(rec.styleAt("fillStyle", "fill", 1), WEIGHT_COLOURS[7]);
  });

  test("hidden with the layer off or no particles", () => {
    const scene = sceneOf();
    assert.equal(new ParticlesLayer().visible(scene), false);
    scene.session.particles = new Float32Array([0, 0, 0, 1]);
    assert.equal(new ParticlesLayer().visible({ ...scene, toggles: { ...scene.toggles, particles: false } }), false);
  });
});
