import assert from "node:assert/strict";
import { describe, test } from "node:test";

import type { SessionInfo, World } from "../src/api";
import { describeSource, formatAge, hasPicture, rowActions } from "../src/sessions_panel";

const base = {
  id: "s",
  world_id: "maze",
  log_id: null,
  state: "running",
  finish_reason: null,
  steps: 0,
  settings: {},
  stats: {},
  error: null,
  live: true,
  snapshot_at: null,
  saving_map: false,
  websocket_url: "/ws/sessions/s",
  downloads: {},
} satisfies SessionInfo;

describe("sessions panel", () => {
  test("ages read at a glance", () => {
    assert.equal(formatAge(-3), "0 s");
    assert.equal(formatAge(59.9), "59 s");
    assert.equal(formatAge(61), "1 min");
    assert.equal(formatAge(7200), "2 h");
    assert.equal(formatAge(3 * 86_400 + 5), "3 d");
  });

  test("the source in words: the world's name, the log, the robot's address", () => {
    const worlds = [{ id: "maze", name: "Small maze" }] as World[];
    assert.equal(describeSource({ ...base, source: "sim" }, worlds), "simulator · Small maze");
    assert.equal(describeSource({ ...base, world_id: "gone", source: "sim" }, worlds), "simulator · gone");
    assert.equal(describeSource({ ...base, world_id: null, log_id: "abc", source: "log" }, worlds), "replay of abc");
    assert.equal(
      describeSource({ ...base, world_id: null, settings: { source: "ev3", ev3_host: "10.0.0.5", ev3_port: 8765 } }, worlds),
      "EV3 10.0.0.5:8765",
    );
  });

  test("pause only while running, stop while the run can go on, nothing for stored sessions", () => {
    assert.deepEqual(rowActions("running", true), { pause: true, stop: true });
    assert.deepEqual(rowActions("paused", true), { pause: false, stop: true });
    assert.deepEqual(rowActions("disconnected", true), { pause: false, stop: true });
    assert.deepEqual(rowActions("finished", true), { pause: false, stop: false });
    assert.deepEqual(rowActions("running", false), { pause: false, stop: false });
  });
});

describe("thumbnails", () => {
  test("asked for once there is a map, or a simulator world to show", () => {
    assert.equal(hasPicture({ ...base, source: "sim" }), true);
    assert.equal(hasPicture({ ...base, source: "ev3" }), false, "an EV3 before its first scan: a 404");
    assert.equal(hasPicture({ ...base, source: "log", steps: 3 }), true);
  });
});
