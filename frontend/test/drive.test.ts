import assert from "node:assert/strict";
import { describe, test } from "node:test";

import type { TeleopCommand } from "../src/controls";
import { describeDriving, HOLD_AFTER_MS, HoldToDrive, REPEAT_MS } from "../src/drive";

/** A HoldToDrive on a fake clock: `advance(ms)` runs the timers that fall due. */
function rig() {
  const sent: TeleopCommand[] = [];
  let now = 0;
  let timers: { at: number; work: () => void; id: number }[] = [];
  let nextId = 1;
  const drive = new HoldToDrive((command) => sent.push(command), {
    setTimeout: (work, delayMs) => {
      timers.push({ at: now + delayMs, work, id: nextId });
      return nextId++;
    },
    clearTimeout: (id) => {
      timers = timers.filter((t) => t.id !== id);
    },
  });
  const advance = (ms: number): void => {
    const end = now + ms;
    for (;;) {
      const due = timers.filter((t) => t.at <= end).sort((a, b) => a.at - b.at)[0];
      if (due === undefined) break;
      timers = timers.filter((t) => t !== due);
      now = due.at;
      due.work();
    }
    now = end;
  };
  return { drive, sent, advance, pending: () => timers.length };
}

describe("HoldToDrive", () => {
  test("a tap sends one command and no stop", () => {
    const r = rig();
    r.drive.press("forward");
    r.advance(100);
    r.drive.release("forward");
    r.advance(2000);
    assert.deepEqual(r.sent, ["forward"]);
    assert.equal(r.pending(), 0);
  });

  test("a hold repeats every REPEAT_MS and its release stops the robot", () => {
    const r = rig();
    r.drive.press("forward");
    r.advance(HOLD_AFTER_MS + 3 * REPEAT_MS);
    r.drive.press("forward"); // the key's auto-repeat adds nothing
    r.drive.release("forward");
    assert.deepEqual(r.sent, ["forward", "forward", "forward", "forward", "forward", "stop"]);
    r.advance(5000);
    assert.equal(r.sent.length, 6, "nothing after the release");
  });

  test("a second key takes over; the first key's release then changes nothing", () => {
    const r = rig();
    r.drive.press("forward");
    r.advance(50);
    r.drive.press("left");
    r.drive.release("forward");
    r.advance(HOLD_AFTER_MS);
    r.drive.release("left");
    assert.deepEqual(r.sent, ["forward", "left", "left", "stop"]);
  });

  test("stop is sent at once and ends a hold; cancel sends nothing", () => {
    const r = rig();
    r.drive.press("back");
    r.advance(HOLD_AFTER_MS + 10);
    r.drive.press("stop");
    r.advance(1000);
    assert.deepEqual(r.sent, ["back", "back", "stop"]);
    r.drive.press("right");
    r.drive.cancel();
    r.advance(1000);
    assert.deepEqual(r.sent, ["back", "back", "stop", "right"]);
    assert.equal(r.drive.holding, null);
  });
});

describe("describeDriving", () => {
  test("what plays, for how long, and what waits", () => {
    assert.equal(describeDriving(null), "");
    assert.equal(describeDriving({ playing: null, pending: null, busy_s: 0 }), "ready");
    assert.equal(describeDriving({ playing: "forward", pending: "left", busy_s: 2.14 }), "driving: forward · 2.1 s · next: left");
  });
});
