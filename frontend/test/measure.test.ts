import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { MeasureLayer } from "../src/layers/measure_layer";
import { coordinateText, describeMeasurement, measure, MeasureTool } from "../src/measure";
import { recordingContext } from "./support/recording_context";
import { sceneOf, viewOf } from "./support/scene";

describe("measure", () => {
  test("distance and bearing, counter-clockwise from +x", () => {
    const m = measure({ x: 0, y: 0 }, { x: 3, y: 4 });
    assert.equal(m.distance_m, 5);
    assert.ok(Math.abs(m.bearing_deg - 53.130102) < 1e-5);
    assert.equal(measure({ x: 1, y: 1 }, { x: 0, y: 1 }).bearing_deg, 180);
    assert.equal(measure({ x: 0, y: 1 }, { x: 0, y: 0 }).bearing_deg, -90);
    assert.equal(describeMeasurement(m), "5.000 m at 53.1° (Δx 3.000 m, Δy 4.000 m)");
    assert.equal(coordinateText({ x: -0.12345, y: 2 }), "-0.123, 2.000");
  });

  test("two taps measure, a third starts again", () => {
    const tool = new MeasureTool();
    tool.click({ x: 0, y: 0 });
    assert.equal(tool.result(), null);
    tool.click({ x: 0, y: 2 });
    assert.equal(tool.result()?.distance_m, 2);
    tool.click({ x: 5, y: 5 });
    assert.deepEqual([tool.from, tool.to], [{ x: 5, y: 5 }, null]);
  });

  test("the layer draws the line and labels it", () => {
    const tool = new MeasureTool();
    const layer = new MeasureLayer(tool);
    assert.equal(layer.visible(sceneOf()), false);
    tool.click({ x: 0, y: 0 });
    tool.click({ x: 1, y: 0 });
    const rec = recordingContext();
    layer.draw(rec.ctx, sceneOf(), viewOf());
    assert.deepEqual(rec.named("lineTo")[0]?.args, [150, 450]);
    assert.equal(rec.named("fillText")[0]?.args[0], "1 m · 0.0°");
  });
});
