/**
 * A session's state, named as the server names it (the session states of
 * backend/service/session.py), and the groups of states the page acts on, each defined here once
 * so that no other module spells out a list of state names.
 */

import type { SessionSource } from "./api";

/** Every state the server reports, in the order of a run's life. */
export const SESSION_STATES = ["created", "running", "paused", "finished", "disconnected", "failed"] as const;

export type SessionState = (typeof SESSION_STATES)[number];

/**
 * What the page holds for the session it shows: the server's state, or "none" (no session shown)
 * or "connecting" (a session is shown but its first frame has not arrived yet).
 */
export type ShownState = SessionState | "none" | "connecting";

/**
 * The state the page acts on: the stream's once its first frame has come (it is newer), the REST
 * record's before that, "none" when no session is shown. Every module asks this one function.
 */
export function effectiveState(record: SessionState | null, stream: ShownState): ShownState {
  if (record === null) return "none";
  return stream === "connecting" || stream === "none" ? record : stream;
}

/** Whether a value read from the server is one of its states (the wire is not trusted). */
export function isSessionState(value: unknown): value is SessionState {
  return (SESSION_STATES as readonly unknown[]).includes(value);
}

/**
 * The run is not over: created, running, paused, or disconnected (a robot whose link was lost
 * can be resumed). Only then does stopping it or changing its speed mean anything.
 */
export function isActive(state: ShownState): boolean {
  return state === "created" || state === "running" || state === "paused" || state === "disconnected";
}

/**
 * Whether start or step carries the shown session on from this state, rather than a new run
 * being made: from created or paused, and for an EV3 also from disconnected (it goes on once
 * the link to the brick is back).
 */
export function canGoOn(state: ShownState, source: SessionSource): boolean {
  if (state === "created" || state === "paused") return true;
  return source === "ev3" && state === "disconnected";
}

/**
 * The state badge's words: the state, and for a finished session why it finished
 * ("finished · explored"); "no session" when none is shown.
 */
export function stateLabel(state: ShownState, finishReason: string | null | undefined): string {
  if (state === "none") return "no session";
  if (state === "finished" && finishReason) return `finished · ${finishReason}`;
  return state;
}

/**
 * The run has halted: paused, disconnected, or ended (finished or failed). The server then
 * writes a final snapshot, so the page waits for it before offering the map files.
 */
export function isHalted(state: ShownState): boolean {
  return state === "paused" || state === "disconnected" || state === "finished" || state === "failed";
}
