/**
 * The session states and the groups of them the page acts on, each group checked against
 * every state the page can hold, so that moving one state in or out shows here.
 */

import assert from "node:assert/strict";
import { describe, test } from "node:test";

import {
  canGoOn,
  isActive,
  isHalted,
  isSessionState,
  SESSION_STATES,
  type ShownState,
  stateLabel,
} from "../src/session_state";

const SHOWN: readonly ShownState[] = [...SESSION_STATES, "none", "connecting"];

/** The states of `SHOWN` for which `predicate` holds. */
function where(predicate: (state: ShownState) => boolean): ShownState[] {
  return SHOWN.filter(predicate);
}

describe("session states", () => {
  test("are the server's six", () => {
    assert.deepEqual([...SESSION_STATES], ["created", "running", "paused", "finished", "disconnected", "failed"]);
  });

  test("a value from the wire is a state only when it is one of them, spelt exactly", () => {
    for (const state of SESSION_STATES) assert.equal(isSessionState(state), true);
    for (const value of ["none", "connecting", "Running", " running", "", null, undefined, 1, {}]) {
      assert.equal(isSessionState(value), false, String(value));
    }
  });

  test("a run is active until it is finished or failed", () => {
    assert.deepEqual(where(isActive), ["created", "running", "paused", "disconnected"]);
  });

  test("it has halted once paused, disconnected or ended", () => {
    assert.deepEqual(where(isHalted), ["paused", "finished", "disconnected", "failed"]);
  });

  test("start or step carries it on from created or paused, an EV3 also from disconnected", () => {
    assert.deepEqual(where((state) => canGoOn(state, "sim")), ["created", "paused"]);
    assert.deepEqual(where((state) => canGoOn(state, "log")), ["created", "paused"]);
    assert.deepEqual(where((state) => canGoOn(state, "ev3")), ["created", "paused", "disconnected"]);
  });

  test("the badge names the state, and for a finished session why it finished", () => {
    assert.equal(stateLabel("finished", "explored"), "finished · explored");
    assert.equal(stateLabel("finished", "end of log"), "finished · end of log");
    assert.equal(stateLabel("finished", null), "finished"); // an older server says no reason
    assert.equal(stateLabel("running", null), "running");
    assert.equal(stateLabel("created", "explored"), "created"); // only a finished run has one
    assert.equal(stateLabel("none", undefined), "no session");
  });
});
