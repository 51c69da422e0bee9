import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { trajectoryLayer, truthPathLayer } from "../../src/layers/path_layer";
import { recordingContext } from "../support/recording_context";
import { sceneOf, viewOf } from "../support/scene";

describe("PathLayer", () => {
  test("points less than a pixel apart are skipped, the last point always drawn", () => {
    const scene = sceneOf();
    for (let i = 0; i <= 100; i += 1) scene.session.trajectory.push(i * 0.001, 0); // 0.1 px apart
    const rec = recordingContext();
    assert.ok(trajectoryLayer.visible(scene));
    trajectoryLayer.draw(rec.ctx, scene, viewOf());
    const lines = rec.named("lineTo");
    assert.ok(lines.length <= 11, `${lines.length} segments for a 10 px path`);
    assert.deepEqual(lines.at(-1)?.args, [60, 450]);
    assert.deepEqual(rec.named("moveTo")[0]?.args, [50, 450]);
  });

  test("each path follows its own toggle and dash", () => {
    const scene = sceneOf();
    scene.session.truthPath.push(0, 0);
    assert.equal(truthPathLayer.visible(scene), false, "one point is no path");
    scene.session.truthPath.push(1, 0);
    assert.ok(truthPathLayer.visible(scene));
    assert.equal(truthPathLayer.visible({ ...scene, toggles: { ...scene.toggles, truth: false } }), false);
    const rec = recordingContext();
    truthPathLayer.draw(rec.ctx, scene, viewOf());
    assert.deepEqual(rec.named("setLineDash")[0]?.args, [[6, 4]]);
  });
});
