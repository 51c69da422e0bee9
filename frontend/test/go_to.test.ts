/**
 * Go to: the goal and its planned path as the frames carry them (`stats.goal` and the
 * `goal_path` section, f64 (K, 2), as backend/service/frames.py writes it), and what a tap is.
 */

import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { encodeFrame } from "../src/bench";
import { isTap, pinchStep } from "../src/canvas_input";
import { SessionModel } from "../src/model";
import { decodeFrame, type GoalReport, sectionOf } from "../src/protocol";
import { describeGoal } from "../src/stats";
import type { TileSurface } from "../src/tile_cache";

const surfaces = (): TileSurface => ({ image: {} as CanvasImageSource, put: () => undefined });

function meta(overrides: Record<string, unknown>): Record<string, unknown> {
  return {
    protocol: 1, session: "s1", seq: 1, epoch: 0, state: "running", stats: {}, step: 0, t: 0,
    pose: [0.63, 0.48, 0], mean_pose: [0.63, 0.48, 0], truth: null, trajectory_from: 0,
    trajectory_length: 0, tile: { size: 2, resolution_m: 0.01, level: 0 }, world: null, ...overrides,
  };
}

/** The model's goal, read afresh (a getter that the compiler would narrow after a check). */
const goalOf = (model: SessionModel) => model.goal;

const DRIVING: GoalReport = { x: 0.35, y: 0.3, status: "driving", detail: null, remaining_m: 0.33 };
const PATH = new Float64Array([0.63, 0.48, 0.5, 0.3, 0.35, 0.3]);

describe("go to", () => {
  test("the goal_path section decodes as the server's (K, 2) f64 waypoints", () => {
    const frame = decodeFrame(
      encodeFrame("update", meta({ stats: { goal: DRIVING } }), { goal_path: { data: PATH, shape: [3, 2] } }),
    );
    const path = sectionOf(frame, "goal_path", Float64Array);
    assert.deepEqual(path?.shape, [3, 2]);
    assert.deepEqual([...(path?.data ?? [])], [...PATH]);
    if (frame.type === "error") throw new Error("an update frame, not an error");
    assert.deepEqual(frame.meta.stats.goal, DRIVING);
  });

  test("the model holds the goal and its path while driving, and drops the path after", () => {
    const model = new SessionModel(surfaces);
    model.reset("s1");
    assert.equal(model.goal, null);
    const driving = encodeFrame("snapshot", meta({ stats: { goal: DRIVING } }), { goal_path: { data: PATH, shape: [3, 2] } });
    assert.ok(model.apply(decodeFrame(driving)));
    assert.equal(goalOf(model)?.status, "driving");
    assert.deepEqual([...model.goalPath], [...PATH]);
    const arrived = { ...DRIVING, status: "arrived", remaining_m: null };
    assert.ok(model.apply(decodeFrame(encodeFrame("update", meta({ seq: 2, stats: { goal: arrived } }), {}))));
    assert.equal(goalOf(model)?.status, "arrived");
    assert.equal(model.goalPath.length, 0);
    model.reset("s2");
    assert.equal(goalOf(model), null);
  });

  test("the stats panel says how the goal is going", () => {
    assert.equal(describeGoal(DRIVING), "driving, 33 cm to go");
    assert.equal(describeGoal({ ...DRIVING, status: "unreachable", remaining_m: null }), "unreachable");
    assert.equal(describeGoal(null), "–");
  });

  test("a press that barely moves is a tap; a drag pans", () => {
    assert.ok(isTap({ x: 10, y: 10 }, { x: 12, y: 13 }));
    assert.ok(!isTap({ x: 10, y: 10 }, { x: 16, y: 10 }));
  });
});

describe("pinchStep", () => {
  test("fingers moving apart zoom in about their midpoint; moving together pans", () => {
    const spread = pinchStep(
      [
        { x: 100, y: 100 },
        { x: 200, y: 100 },
      ],
      [
        { x: 50, y: 100 },
        { x: 250, y: 100 },
      ],
    );
    assert.equal(spread.factor, 2);
    assert.deepEqual(spread.anchor, { x: 150, y: 100 });
    assert.deepEqual([spread.dx, spread.dy], [0, 0]);
    const slide = pinchStep(
      [
        { x: 0, y: 0 },
        { x: 10, y: 0 },
      ],
      [
        { x: 5, y: 20 },
        { x: 15, y: 20 },
      ],
    );
    assert.equal(slide.factor, 1);
    assert.deepEqual([slide.dx, slide.dy], [5, 20]);
    const touching = pinchStep(
      [
        { x: 1, y: 1 },
        { x: 1, y: 1 },
      ],
      [
        { x: 1, y: 1 },
        { x: 50, y: 1 },
      ],
    );
    assert.equal(touching.factor, 1, "no zoom from fingers that started on one spot");
  });
});
