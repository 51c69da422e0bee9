import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { encodeFrame } from "../src/bench";
import { buttonStates, isFormField, keyToCommand } from "../src/controls";
import { SessionModel } from "../src/model";
import { decodeFrame } from "../src/protocol";
import { formatStats } from "../src/stats";
import { backoffMs, describeLink } from "../src/stream";
import type { TileSurface } from "../src/tile_cache";

const surfaces = (): TileSurface => ({ image: {} as CanvasImageSource, put: () => undefined });

function meta(overrides: Record<string, unknown>): Record<string, unknown> {
  return {
    protocol: 1, session: "s1", seq: 1, epoch: 0, state: "running", stats: {}, step: 0, t: 0,
    pose: [0, 0, 0], mean_pose: [0, 0, 0], truth: [0, 0, 0], trajectory_from: 0, trajectory_length: 0,
    tile: { size: 2, resolution_m: 0.01, level: 0 }, world: null, ...overrides,
  };
}

function trajectoryRows(from: number, count: number): Float64Array {
  const rows = new Float64Array(count * 4);
  for (let i = 0; i < count; i += 1) rows.set([from + i, from + i, 0, 0], 4 * i);
  return rows;
}

function frameOf(type: "snapshot" | "update", m: Record<string, unknown>, rows: Float64Array, tiles: [number, number, number][] = []) {
  const xy = new Int32Array(tiles.flatMap(([tx, ty]) => [tx, ty]));
  const cells = new Uint8Array(tiles.length * 4);
  tiles.forEach(([, , v], i) => cells.fill(v, 4 * i, 4 * i + 4));
  return decodeFrame(
    encodeFrame(type, m, {
      trajectory: { data: rows, shape: [rows.length / 4, 4] },
      tile_xy: { data: xy, shape: [tiles.length, 2] },
      tile_cells: { data: cells, shape: [tiles.length, 2, 2] },
    }),
  );
}

describe("SessionModel", () => {
  test("a snapshot starts over, updates add tiles and trajectory rows", () => {
    const model = new SessionModel(surfaces);
    model.reset("s1");
    assert.ok(model.apply(frameOf("snapshot", meta({ trajectory_length: 3 }), trajectoryRows(0, 3), [[0, 0, 0]])));
    assert.equal(model.trajectory.length, 3);
    assert.equal(model.tiles.size, 1);
    assert.equal(model.fresh, true);
    assert.ok(model.apply(frameOf("update", meta({ seq: 2, trajectory_from: 3, truth: [0.5, 0, 0] }), trajectoryRows(3, 2), [[1, 0, 254], [0, 0, 254]])));
    assert.equal(model.trajectory.length, 5);
    assert.equal(model.trajectory.points[2 * 4], 4);
    assert.equal(model.tiles.size, 2);
    assert.equal(model.tiles.occupiedCells, 8);
    assert.equal(model.truthPath.length, 2);
    assert.equal(model.state, "running");
  });

  test("rows that overlap what it holds replace them (the server wins)", () => {
    const model = new SessionModel(surfaces);
    model.apply(frameOf("snapshot", meta({}), trajectoryRows(0, 5)));
    model.apply(frameOf("update", meta({ trajectory_from: 2 }), trajectoryRows(2, 1)));
    assert.equal(model.trajectory.length, 3);
  });

  test("a snapshot's truth_trajectory restores the whole true path after a reconnect", () => {
    const model = new SessionModel(surfaces);
    const rows = trajectoryRows(0, 4);
    const truth = new Float64Array([0, 0, 0.1, 0, 0.2, 0, 0.3, 0.05]);
    const snapshot = decodeFrame(
      encodeFrame("snapshot", meta({ trajectory_length: 4, truth: [0.3, 0.05, 0] }), {
        trajectory: { data: rows, shape: [4, 4] },
        truth_trajectory: { data: truth, shape: [4, 2] },
      }),
    );
    assert.ok(model.apply(snapshot));
    assert.equal(model.truthPath.length, 4);
    assert.equal(model.truthPath.points[2 * 3 + 1], 0.05);
    const update = decodeFrame(
      encodeFrame("update", meta({ seq: 2, trajectory_from: 4, truth: [0.4, 0.05, 0] }), {
        trajectory: { data: trajectoryRows(4, 1), shape: [1, 4] },
        truth_trajectory: { data: new Float64Array([0.4, 0.05]), shape: [1, 2] },
      }),
    );
    assert.ok(model.apply(update));
    assert.equal(model.truthPath.length, 5);
    assert.equal(model.truthPath.points[2 * 4], 0.4);
  });

  test("the odometry path follows the rows, rewritten from trajectory_from like the estimate", () => {
    const model = new SessionModel(surfaces);
    const odometry = (from: number, count: number): Float64Array =>
      new Float64Array(Array.from({ length: count }, (_, i) => [10 + from + i, -(from + i)]).flat());
    const frame = (type: "snapshot" | "update", from: number, count: number) =>
      decodeFrame(
        encodeFrame(type, meta({ seq: from + 1, trajectory_from: from, trajectory_length: from + count }), {
          trajectory: { data: trajectoryRows(from, count), shape: [count, 4] },
          odometry_trajectory: { data: odometry(from, count), shape: [count, 2] },
        }),
      );
    assert.ok(model.apply(frame("snapshot", 0, 4)));
    assert.equal(model.odometryPath.length, 4);
    assert.ok(model.apply(frame("update", 2, 3))); // rows 2 … 4: the tail was rewritten
    assert.equal(model.odometryPath.length, 5);
    assert.equal(model.odometryPath.length, model.trajectory.length);
    assert.deepEqual([...model.odometryPath.points.slice(0, 10)], [10, -0, 11, -1, 12, -2, 13, -3, 14, -4]);
  });

  test("an update of another epoch asks for a resynchronisation", () => {
    const model = new SessionModel(surfaces);
    model.apply(frameOf("snapshot", meta({}), trajectoryRows(0, 1)));
    assert.equal(model.apply(frameOf("update", meta({ epoch: 1 }), trajectoryRows(1, 1))), false);
    assert.ok(model.apply(frameOf("snapshot", meta({ epoch: 1 }), trajectoryRows(0, 0))));
    assert.equal(model.trajectory.length, 0);
    assert.equal(model.epoch, 1);
  });
});

describe("controls", () => {
  test("W/A/S/D and the arrow keys drive", () => {
    assert.equal(keyToCommand("w"), "forward");
    assert.equal(keyToCommand("W"), "forward");
    assert.equal(keyToCommand("ArrowUp"), "forward");
    assert.equal(keyToCommand("s"), "back");
    assert.equal(keyToCommand("ArrowDown"), "back");
    assert.equal(keyToCommand("a"), "left");
    assert.equal(keyToCommand("ArrowLeft"), "left");
    assert.equal(keyToCommand("d"), "right");
    assert.equal(keyToCommand("ArrowRight"), "right");
    assert.equal(keyToCommand("q"), null);
  });

  test("typing in a form field does not drive", () => {
    const element = (tagName: string, extra: object = {}) => ({ tagName, ...extra }) as unknown as EventTarget;
    assert.equal(isFormField(element("INPUT", { type: "text" })), true);
    assert.equal(isFormField(element("INPUT", { type: "number" })), true);
    assert.equal(isFormField(element("TEXTAREA")), true);
    assert.equal(isFormField(element("SELECT")), true);
    assert.equal(isFormField(element("DIV", { isContentEditable: true })), true);
    assert.equal(isFormField(element("INPUT", { type: "checkbox" })), false);
    assert.equal(isFormField(element("BUTTON")), false);
    assert.equal(isFormField(element("CANVAS")), false);
    assert.equal(isFormField(null), false);
  });

  test("buttons follow the session state", () => {
    assert.deepEqual(buttonStates("running", true), { start: false, pause: true, step: false, reset: true, startLabel: "Start" });
    assert.equal(buttonStates("paused", true).startLabel, "Resume");
    assert.equal(buttonStates("none", false).start, false);
    assert.equal(buttonStates("none", true).start, true);
    assert.equal(buttonStates("finished", true).startLabel, "New run");
  });
});

describe("stats and the link", () => {
  test("figures in words and units; unknown as a dash", () => {
    const text = formatStats(
      { steps: 50, scans_per_s: 140.2, effective_sample_size: 61.3, particles: 100, position_error_m: 0.012, coverage: 0.83, known_area_m2: 0.91, robot_time_s: 610.5, bumps: 0 },
      200,
      49,
    );
    assert.equal(text.steps, "50 / 200");
    assert.equal(text.rate, "140");
    assert.equal(text.ess, "61 of 100");
    assert.equal(text.error, "1.2 cm");
    assert.equal(text.coverage, "83 %");
    assert.equal(text.area, "0.91 m²");
    assert.equal(text.time, "10 min 11 s");
    assert.equal(text.progress, 0.25);
    const unknown = formatStats({ position_error_m: null }, null, null);
    assert.equal(unknown.error, "–");
    assert.equal(unknown.steps, "–");
    assert.equal(unknown.progress, 0);
    assert.equal(unknown.rightAngles, "–");
    assert.equal(formatStats({ right_angle_confidence: null }, null, null).rightAngles, "off");
    assert.equal(formatStats({ right_angle_confidence: 1 }, null, null).rightAngles, "in use");
    assert.equal(formatStats({ right_angle_confidence: 0.62 }, null, null).rightAngles, "partly (62 %)");
    assert.equal(formatStats({ right_angle_confidence: 0 }, null, null).rightAngles, "walls not square");
  });

  test("reconnection backs off, up to 10 s", () => {
    assert.deepEqual([1, 2, 3, 4, 5, 6, 7].map((n) => backoffMs(n)), [500, 1000, 2000, 4000, 8000, 10000, 10000]);
    assert.equal(describeLink({ kind: "connected" }), "live");
    assert.equal(describeLink({ kind: "waiting", attempt: 2, delayMs: 1000 }), "connection lost — retrying in 1 s");
  });
});

describe("space on a button", () => {
  test("presses the button rather than stopping the robot", async () => {
    const { isActivatable } = await import("../src/controls");
    assert.equal(isActivatable({ tagName: "BUTTON" } as unknown as EventTarget), true);
    assert.equal(isActivatable({ tagName: "SUMMARY" } as unknown as EventTarget), true);
    assert.equal(isActivatable({ tagName: "CANVAS" } as unknown as EventTarget), false);
  });
});
