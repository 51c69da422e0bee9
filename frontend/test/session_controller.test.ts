import assert from "node:assert/strict";
import { describe, test } from "node:test";

import type { SessionInfo } from "../src/api";
import { SessionModel } from "../src/model";
import {
  FINAL_MAP_POLL_MS,
  SESSION_POLL_MS,
  SessionController,
  type SessionControllerDeps,
  type StreamLike,
  settingsOf,
} from "../src/session_controller";
import { effectiveState } from "../src/session_state";
import type { LinkState, StreamHandlers } from "../src/stream";
import { surfaces } from "./support/scene";

function info(overrides: Partial<SessionInfo> = {}): SessionInfo {
  return {
    id: "abc",
    world_id: "maze",
    log_id: null,
    state: "running",
    finish_reason: null,
    steps: 3,
    settings: { particles: 50, policy: "explore", speed: 5, max_steps: 100, rectilinear_walls: true, source: "sim" },
    stats: {},
    error: null,
    live: true,
    snapshot_at: null,
    saving_map: false,
    websocket_url: "/ws/sessions/abc",
    downloads: {},
    ...overrides,
  };
}

/** The controller with fake timers, a fake stream and a scripted REST record. */
function rig(records: SessionInfo[]) {
  const timers: { work: () => void; delayMs: number; cleared: boolean }[] = [];
  const hashes: (string | null)[] = [];
  const streams: { url: string; handlers: StreamHandlers; opened: boolean; closed: boolean }[] = [];
  const downloads: [string | null, boolean, boolean][] = [];
  const errors: (string | null)[] = [];
  let changed = 0;
  const deps: SessionControllerDeps = {
    getSession: () => {
      const next = records.shift();
      return next ? Promise.resolve(next) : Promise.reject(new Error("no more records"));
    },
    openStream: (url, handlers) => {
      const entry = { url, handlers, opened: false, closed: false };
      streams.push(entry);
      const stream: StreamLike = {
        open: () => {
          entry.opened = true;
        },
        close: () => {
          entry.closed = true;
        },
        drop: () => undefined,
        send: () => false,
        state: { kind: "idle" } as LinkState,
        framesReceived: 0,
      };
      return stream;
    },
    setTimeout: (work, delayMs) => timers.push({ work, delayMs, cleared: false }) - 1,
    clearTimeout: (handle) => {
      const timer = timers[handle];
      if (timer) timer.cleared = true;
    },
    setHash: (hash) => hashes.push(hash),
  };
  const model = new SessionModel(surfaces);
  const controller = new SessionController(model, deps, {
    changed: () => {
      changed += 1;
    },
    error: (message) => errors.push(message),
    link: () => undefined,
    downloads: (id, available, final) => downloads.push([id, available, final]),
  });
  const pending = () => timers.filter((t) => !t.cleared);
  /** Run the newest timer that has not been cleared, and wait for its request. */
  const fire = async (): Promise<number> => {
    const timer = pending().at(-1);
    assert.ok(timer, "a poll is scheduled");
    timer.cleared = true;
    timer.work();
    await new Promise((resolve) => setImmediate(resolve));
    return timer.delayMs;
  };
  return { controller, model, timers, pending, fire, hashes, streams, downloads, errors, changes: () => changed };
}

describe("effectiveState", () => {
  test("the stream's state once it has one, the record's before, none without a session", () => {
    assert.equal(effectiveState(null, "running"), "none");
    assert.equal(effectiveState("paused", "connecting"), "paused");
    assert.equal(effectiveState("paused", "running"), "running");
  });
});

describe("SessionController", () => {
  test("attach opens the stream, names the session in the URL and polls; detach undoes it all", () => {
    const r = rig([]);
    r.controller.attach(info());
    assert.equal(r.controller.id, "abc");
    assert.equal(r.controller.state, "running");
    assert.deepEqual(settingsOf(info()).speed, 5);
    assert.equal(r.streams[0]?.url, "/ws/sessions/abc");
    assert.ok(r.streams[0]?.opened);
    assert.deepEqual(r.hashes, ["#session=abc"]);
    assert.deepEqual(r.downloads.at(-1), ["abc", false, false]);
    assert.equal(r.pending()[0]?.delayMs, SESSION_POLL_MS);
    r.controller.detach();
    assert.ok(r.streams[0]?.closed);
    assert.equal(r.controller.state, "none");
    assert.equal(r.pending().length, 0);
    assert.deepEqual(r.hashes, ["#session=abc", null]);
    assert.deepEqual(r.downloads.at(-1), [null, false, false]);
  });

  test("after the run halts, the map files wait for the final snapshot", async () => {
    const r = rig([info({ state: "paused", snapshot_at: 1, saving_map: true }), info({ state: "paused", snapshot_at: 2 })]);
    r.controller.attach(info({ snapshot_at: 1 }));
    r.model.state = "paused";
    assert.ok(r.controller.noticeState());
    assert.equal(r.controller.noticeState(), false, "a state is noticed once");
    assert.deepEqual(r.downloads.at(-1), ["abc", true, false]);
    assert.equal(await r.fire(), 300);
    assert.deepEqual(r.downloads.at(-1), ["abc", true, false], "still saving: not final");
    assert.equal(r.pending().at(-1)?.delayMs, FINAL_MAP_POLL_MS);
    await r.fire();
    assert.deepEqual(r.downloads.at(-1), ["abc", true, true]);
    assert.equal(r.pending().length, 0, "a halted session with its files is not polled again");
  });

  test("an answer for a session no longer shown is ignored", async () => {
    const r = rig([info({ state: "finished", error: "stale" })]);
    r.controller.attach(info());
    const poll = r.pending()[0];
    assert.ok(poll);
    poll.work(); // the request for abc is out…
    r.controller.attach(info({ id: "def", websocket_url: "/ws/sessions/def" })); // …when def is shown
    await new Promise((resolve) => setImmediate(resolve));
    assert.equal(r.controller.id, "def");
    assert.equal(r.controller.session?.state, "running");
    assert.deepEqual(r.errors, []);
    r.controller.update(info({ state: "paused" }));
    assert.equal(r.controller.session?.state, "running", "a control answer for abc does not touch def");
  });

  test("a failed request polls again; the record's error is told", async () => {
    const r = rig([info({ error: "link lost" })]);
    r.controller.attach(info());
    await r.fire();
    assert.deepEqual(r.errors, ["link lost"]);
    await r.fire(); // no more records: the request fails
    assert.equal(r.pending().length, 1, "it tries again");
  });
});
