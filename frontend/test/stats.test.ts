/** Durations in words: rounded before they are split into hours, minutes and seconds. */

import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { formatDuration } from "../src/stats";

describe("formatDuration", () => {
  test("seconds under a minute keep a decimal", () => {
    assert.equal(formatDuration(0), "0.0 s");
    assert.equal(formatDuration(12.34), "12.3 s");
  });
  test("a value that rounds up to the next unit carries into it", () => {
    assert.equal(formatDuration(59.96), "1 min 00 s");
    assert.equal(formatDuration(119.6), "2 min 00 s");
    assert.equal(formatDuration(5999.6), "1 h 40 min");
    assert.equal(formatDuration(3599.7), "1 h 00 min");
  });
  test("minutes and seconds under an hour, hours and minutes beyond", () => {
    assert.equal(formatDuration(245), "4 min 05 s");
    assert.equal(formatDuration(59_603), "16 h 33 min");
  });
});
