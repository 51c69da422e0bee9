import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { GoalLayer } from "../../src/layers/goal_layer";
import { recordingContext } from "../support/recording_context";
import { sceneOf, viewOf } from "../support/scene";

describe("GoalLayer", () => {
  test("drawn only while the robot drives to the goal, counting the path's points", () => {
    const scene = sceneOf();
    const layer = new GoalLayer();
    assert.equal(layer.visible(scene), false);
    scene.session.stats = { goal: { x: 1, y: 1, status: "driving" } } as never;
    scene.session.goalPath = new Float64Array([0, 0, 0.5, 0.5, 1, 1]);
    assert.ok(layer.visible(scene));
    const rec = recordingContext();
    layer.draw(rec.ctx, scene, viewOf());
    assert.equal(layer.pathPoints, 3);
    assert.equal(layer.pathsDrawn, 1);
    assert.deepEqual((rec.named("arc")[0]?.args as number[]).slice(0, 2), [150, 350]);
    scene.session.stats = { goal: { x: 1, y: 1, status: "reached" } } as never;
    assert.equal(layer.visible(scene), false);
    assert.equal(layer.pathPoints, 0, "no path is drawn once the goal is reached");
  });
});
