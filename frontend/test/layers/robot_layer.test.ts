import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { ROBOT_STYLES, RobotLayer, TruthRobotLayer } from "../../src/layers/robot_layer";
import { recordingContext } from "../support/recording_context";
import { sceneOf, viewOf, WORLD } from "../support/scene";

describe("RobotLayer", () => {
  test("draws the estimate where the map frame puts it, heading along +x", () => {
    const scene = sceneOf();
    scene.session.pose = [1, 2, 0];
    const layer = new RobotLayer();
    assert.ok(layer.visible(scene));
    const rec = recordingContext();
    layer.draw(rec.ctx, scene, viewOf());
    const [x, y, r] = rec.named("arc")[0]?.args as number[];
    assert.deepEqual([x, y], [150, 250]);
    assert.ok(Math.abs((r as number) - 7) < 1e-9, "the footprint's 7 cm at 100 px/m");
    const [hx, hy] = rec.named("lineTo")[0]?.args as number[];
    assert.ok(Math.abs((hx as number) - 160.5) < 1e-9 && hy === 250, "the heading points along +x");
    assert.equal(rec.styleAt("strokeStyle", "stroke", 0), ROBOT_STYLES.estimate.rim);
  });

  test("a lost link draws the robot stale: grey fill and a dashed amber rim", () => {
    const scene = sceneOf({ linkLost: true });
    scene.session.pose = [0, 0, 0];
    const rec = recordingContext();
    new RobotLayer().draw(rec.ctx, scene, viewOf());
    assert.equal(rec.styleAt("fillStyle", "fill", 0), ROBOT_STYLES.stale.fill);
    assert.equal(rec.styleAt("strokeStyle", "stroke", 0), ROBOT_STYLES.stale.rim);
    assert.deepEqual(rec.named("setLineDash")[0]?.args, [ROBOT_STYLES.stale.dash]);
  });

  test("before any session it shows the picked world's start, and nothing without a world", () => {
    const layer = new RobotLayer();
    assert.equal(layer.visible(sceneOf({ previewStart: [0.5, 0.5, 0] })), false);
    const scene = sceneOf({ world: WORLD, previewStart: [0.5, 0.5, Math.PI / 2] });
    assert.ok(layer.visible(scene));
    const rec = recordingContext();
    layer.draw(rec.ctx, scene, viewOf());
    assert.deepEqual((rec.named("arc")[0]?.args as number[]).slice(0, 2), [100, 400]);
  });

  test("the true robot is a ghost, shown only with the truth layer on", () => {
    const scene = sceneOf();
    const ghost = new TruthRobotLayer();
    assert.equal(ghost.visible(scene), false);
    scene.session.truth = [1, 1, 0];
    assert.ok(ghost.visible(scene));
    assert.equal(ghost.visible({ ...scene, toggles: { ...scene.toggles, truth: false } }), false);
    const rec = recordingContext();
    ghost.draw(rec.ctx, scene, viewOf());
    assert.equal(rec.named("fill").length, 0);
    assert.equal(rec.styleAt("strokeStyle", "stroke", 0), ROBOT_STYLES.ghost.rim);
  });
});
