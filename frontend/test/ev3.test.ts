import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { ApiError, describeFailure } from "../src/api";
import { describeRobot, readTarget } from "../src/ev3";

describe("EV3 panel", () => {
  test("checks the fields and says what is missing", () => {
    assert.deepEqual(readTarget(" 192.168.0.42 ", "8765", "s3cret"), { host: "192.168.0.42", port: 8765, token: "s3cret" });
    assert.match(readTarget("", "8765", "x") as string, /address/);
    assert.match(readTarget("ev3 dev", "8765", "x") as string, /spaces/);
    assert.match(readTarget("ev3dev.local", "0", "x") as string, /port/);
    assert.match(readTarget("ev3dev.local", "70000", "x") as string, /port/);
    assert.match(readTarget("ev3dev.local", "8765", "") as string, /token/);
  });

  test("describes the robot in words", () => {
    const status = {
      connected: true, host: "10.0.0.2", port: 8765, battery_v: 7.912, devices: {}, hardware: "ev3dev",
      last_error: null, last_stop_reason: null, reconnect_count: 0, bump_count: 0,
    };
    assert.deepEqual(describeRobot(status), { status: "connected to 10.0.0.2:8765 · ev3dev", battery: "7.91 V" });
    const down = describeRobot({ ...status, connected: false, battery_v: null, hardware: null, last_error: "timed out" });
    assert.deepEqual(down, { status: "link down (10.0.0.2:8765): timed out", battery: "–" });
  });
});

describe("REST failures in words", () => {
  test("the server's detail wins", () => {
    assert.equal(describeFailure(415, { detail: "not an image — upload a PNG" }, "Uploading"), "not an image — upload a PNG");
  });
  test("without one, the status is explained", () => {
    assert.equal(describeFailure(429, null, "Starting"), "Starting failed: too many sessions are running; pause or stop one first");
    assert.equal(describeFailure(418, "teapot", "Brewing"), "Brewing failed: HTTP 418");
  });
  test("ApiError keeps the status", () => {
    const error = new ApiError("no", 404);
    assert.equal(error.status, 404);
    assert.equal(error.message, "no");
    assert.ok(error instanceof Error);
  });
});
