/**
 * The session the dashboard shows: attaching its stream (a snapshot, then updates), detaching,
 * polling its REST record while it runs, and waiting for the final snapshot after a pause or the
 * end before the map files are offered. The Run panel, the EV3 panel and the sessions panel act
 * on the session through this; none of them holds the session itself.
 */

import type { Policy, SessionInfo, SessionSource } from "./api";
import type { SessionModel } from "./model";
import type { Frame } from "./protocol";
import { effectiveState, isHalted, type ShownState } from "./session_state";
import type { LinkState, StreamHandlers } from "./stream";

/** How often a running session's REST record is refreshed (snapshots come every 5 s). */
export const SESSION_POLL_MS = 3_000;
/** How often, while the final snapshot is still being written. */
export const FINAL_MAP_POLL_MS = 500;

/** The settings a session was made with, as the Run panel compares them. */
export interface RunSettings {
  source: SessionSource;
  world_id: string;
  policy: Policy;
  particles: number;
  max_steps: number;
  speed: number;
  rectilinear_walls: boolean;
}

export function settingsOf(info: SessionInfo): RunSettings {
  return {
    source: info.settings.source ?? (info.log_id ? "log" : "sim"),
    world_id: info.world_id ?? "",
    policy: (info.settings.policy ?? "explore") as Policy,
    particles: Number(info.settings.particles ?? 0),
    max_steps: Number(info.settings.max_steps ?? 0),
    speed: Number(info.settings.speed ?? 0),
    rectilinear_walls: info.settings.rectilinear_walls !== false,
  };
}

/** The part of the stream the controller uses (a SessionStream; a fake in the unit tests). */
export interface StreamLike {
  open(): void;
  close(): void;
  drop(): void;
  send(message: object): boolean;
  readonly state: LinkState;
  readonly framesReceived: number;
}

export interface SessionControllerDeps {
  getSession(id: string): Promise<SessionInfo>;
  openStream(url: string, handlers: StreamHandlers): StreamLike;
  setTimeout(work: () => void, delayMs: number): number;
  clearTimeout(handle: number): void;
  /** The page's address fragment (`#session=…`), or null to leave the URL alone. */
  setHash(hash: string | null): void;
}

export interface SessionControllerEvents {
  /** The shown session or its REST record changed: buttons and panels update. */
  changed(): void;
  /** A message for the session's error line (null clears it). */
  error(message: string | null): void;
  /** The stream's connection state. */
  link(state: LinkState): void;
  /** Which map files can be offered: `available` once a snapshot exists, `final` when complete. */
  downloads(sessionId: string | null, available: boolean, final: boolean): void;
}

export class SessionController {
  session: SessionInfo | null = null;
  settings: RunSettings | null = null;
  stream: StreamLike | null = null;
  private pollTimer: number | null = null;
  /** After a pause or the end: waiting for the final snapshot's files (`saving_map`). */
  private awaitingFinalMap = false;
  private noticedState: ShownState | null = null;

  constructor(
    readonly model: SessionModel,
    private readonly deps: SessionControllerDeps,
    private readonly events: SessionControllerEvents,
  ) {}

  /** The shown session's state: the stream's, or the REST record's until the first frame. */
  get state(): ShownState {
    return effectiveState(this.session?.state ?? null, this.model.state);
  }

  get id(): string | null {
    return this.session?.id ?? null;
  }

  /** Show a session: open its stream and start polling its record. */
  attach(info: SessionInfo): void {
    this.detach();
    this.session = info;
    this.settings = settingsOf(info);
    this.model.reset(info.id);
    this.noticedState = null;
    this.deps.setHash(`#session=${info.id}`);
    this.stream = this.deps.openStream(info.websocket_url, {
      frame: (frame) => this.onFrame(frame),
      state: (state) => this.events.link(state),
    });
    this.stream.open();
    this.events.downloads(info.id, info.snapshot_at !== null, info.state !== "running");
    this.schedulePoll();
    this.events.changed();
  }

  /** Show no session: the stream closes, the session goes on on the server. */
  detach(): void {
    const had = this.session !== null;
    this.stream?.close();
    this.stream = null;
    this.session = null;
    this.settings = null;
    this.model.reset(null);
    this.noticedState = null;
    this.events.downloads(null, false, false);
    this.events.link({ kind: "idle" });
    if (this.pollTimer !== null) this.deps.clearTimeout(this.pollTimer);
    this.pollTimer = null;
    this.awaitingFinalMap = false;
    if (had) {
      this.deps.setHash(null);
      this.events.changed();
    }
  }

  /** A fresh REST record of the shown session (the answer to a control). */
  update(info: SessionInfo): void {
    if (this.session?.id !== info.id) return;
    this.session = info;
    if (this.settings !== null) this.settings.speed = Number(info.settings.speed ?? this.settings.speed);
    this.events.changed();
  }

  /** Send a message on the stream; false when it is not connected (use REST then). */
  send(message: object): boolean {
    return this.stream?.send(message) ?? false;
  }

  /**
   * Call after each drawn frame: when the state has changed, and the run has halted, wait for the
   * final snapshot's files before offering them.
   */
  noticeState(): boolean {
    const state = this.model.state;
    if (state === this.noticedState) return false;
    this.noticedState = state;
    if (isHalted(state) && this.session !== null) {
      this.awaitingFinalMap = true;
      this.events.downloads(this.session.id, this.session.snapshot_at !== null, false);
      this.schedulePoll(300);
    }
    this.events.changed();
    return true;
  }

  private onFrame(frame: Frame): void {
    if (frame.type === "error") {
      this.events.error(frame.meta.detail);
      return;
    }
    if (!this.model.apply(frame)) {
      // an update we cannot place: reconnect, which starts with a fresh snapshot
      this.stream?.drop();
    }
  }

  private schedulePoll(delayMs = SESSION_POLL_MS): void {
    if (this.pollTimer !== null) this.deps.clearTimeout(this.pollTimer);
    this.pollTimer = this.deps.setTimeout(() => void this.refresh(), delayMs);
  }

  /** Ask the REST record again (it says when the map files are there to download). */
  async refresh(): Promise<void> {
    this.pollTimer = null;
    const id = this.session?.id;
    if (id === undefined) return;
    let again = false;
    try {
      const info = await this.deps.getSession(id);
      if (this.session?.id !== id) return;
      this.session = info;
      // after a pause or the end, the final snapshot (all files) replaces the running one
      const pending = this.awaitingFinalMap && info.saving_map;
      if (!pending) this.awaitingFinalMap = false;
      this.events.downloads(id, info.snapshot_at !== null, info.state !== "running" && !pending);
      if (info.error) this.events.error(info.error);
      this.events.changed();
      again = pending || info.snapshot_at === null || !isHalted(info.state);
    } catch {
      again = true; // the connection indicator already says when the server is gone
    }
    if (again && this.session?.id === id) {
      this.schedulePoll(this.awaitingFinalMap ? FINAL_MAP_POLL_MS : SESSION_POLL_MS);
    }
  }
}
