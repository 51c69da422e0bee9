/**
 * Entry point of the dashboard: wires the page's elements to their modules.
 *
 * Debug hook (read-only, for the end-to-end tests and for curious users in the console):
 * `window.__ev3slam` has getters `sessionId`, `shownWorld` (the world drawn under the map),
 * `state`, `step`, `pose` (best particle, map frame),
 * `truth`, `tileCount`, `occupiedCells`, `framesReceived`, `framesApplied`, `framesDrawn`,
 * `drawMs`, `connection` (the WebSocket state: idle, connecting, connected, waiting, closed),
 * `goal` (the last go-to goal: x, y, status, detail, remaining_m), `goalPathPoints` (points of
 * the planned path in the last drawn frame), `goalPathsDrawn` (frames drawn with one),
 * `goToActive` (the "Go to" tool is on), `screenOf(x, y)` (where a map-frame point lies on the
 * canvas, CSS pixels from its top-left corner), and one action, `dropConnection()`, which
 * closes the WebSocket as a network failure would (the dashboard then reconnects and
 * resynchronises from the snapshot).
 *
 * Go to: with the "Go to" tool on (or with shift held), a tap on the map sends the robot there
 * (`go_to` in docs/protocol.md); another tap replaces the goal, a teleop key cancels it.
 *
 * `?bench=1` runs the drawing benchmark instead of the app (see bench.ts).
 */

import {
  Api,
  ApiError,
  type LogSessionRequest,
  type Policy,
  type SessionInfo,
  type SessionSource,
  type World,
} from "./api";
import { attachCanvasInput } from "./canvas_input";
import { buttonStates, listenForKeys, type TeleopCommand } from "./controls";
import { updateDownloads } from "./downloads";
import { Ev3Panel, serverSupportsEv3 } from "./ev3";
import { checkHealth, showHealth } from "./health";
import { SessionModel } from "./model";
import type { Frame } from "./protocol";
import { Renderer } from "./renderer";
import { LogReplay } from "./replay";
import { canGoOn, isActive, isHalted, type ShownState, stateLabel } from "./session_state";
import { formatStats, showStats } from "./stats";
import { describeLink, type LinkState, SessionStream } from "./stream";
import { browserSurfaces } from "./tile_cache";
import { WorldPicker } from "./worlds";

/** How often the connection indicator asks the server again. */
const HEALTH_POLL_MS = 10_000;
/** How often a running session's REST record is refreshed (snapshots come every 5 s). */
const SESSION_POLL_MS = 3_000;

function byTestId<T extends HTMLElement>(testId: string): T {
  const element = document.querySelector<T>(`[data-testid="${testId}"]`);
  if (element === null) {
    throw new Error(`index.html has no element with data-testid="${testId}"`);
  }
  return element;
}

function byId<T extends HTMLElement>(id: string): T {
  const element = document.getElementById(id);
  if (element === null) throw new Error(`index.html has no element with id="${id}"`);
  return element as T;
}

function watchHealth(indicator: HTMLElement): void {
  const poll = async (): Promise<void> => {
    showHealth(indicator, await checkHealth());
    window.setTimeout(() => void poll(), HEALTH_POLL_MS);
  };
  showHealth(indicator, { kind: "checking" });
  void poll();
}

interface RunSettings {
  source: SessionSource;
  world_id: string;
  policy: Policy;
  particles: number;
  max_steps: number;
  speed: number;
  rectilinear_walls: boolean;
}

class Dashboard {
  readonly api = new Api();
  readonly model = new SessionModel(browserSurfaces);
  readonly renderer: Renderer;
  readonly worlds: WorldPicker;
  readonly ev3: Ev3Panel;
  readonly replay: LogReplay;
  stream: SessionStream | null = null;
  session: SessionInfo | null = null;
  private settings: RunSettings | null = null;
  private shownSeq = -2;
  private shownState: ShownState | null = null;
  private pollTimer: number | null = null;
  /** After a pause or the end: waiting for the final snapshot's files (`saving_map`). */
  private awaitingFinalMap = false;
  private busy = false;
  /** The user set the wall-prior box: replays send it (else the server picks by the sensor). */
  private wallsChosen = false;
  /** The "Go to" tool: a tap on the map picks the robot's goal. */
  private goToOn = false;
  /** The goal whose outcome the page last told the user about (x, y and status). */
  private toldGoal = "";

  private readonly buttons = {
    start: byTestId<HTMLButtonElement>("start"),
    pause: byTestId<HTMLButtonElement>("pause"),
    step: byTestId<HTMLButtonElement>("step"),
    reset: byTestId<HTMLButtonElement>("reset"),
    goTo: byTestId<HTMLButtonElement>("go-to"),
  };
  private readonly fields = {
    policy: byId<HTMLSelectElement>("policy"),
    particles: byId<HTMLInputElement>("particles"),
    speed: byId<HTMLSelectElement>("speed"),
    maxSteps: byId<HTMLInputElement>("max-steps"),
    squareWalls: byId<HTMLInputElement>("square-walls"),
  };
  private readonly sessionError = byTestId<HTMLElement>("session-error");
  private readonly link = byTestId<HTMLElement>("connection");
  private readonly badge = byId<HTMLElement>("state-badge");
  private readonly downloads = byTestId<HTMLElement>("download-menu");

  constructor() {
    this.api.onUnauthorized = () => {
      byTestId("sign-in").hidden = false;
    };
    const canvas = byTestId<HTMLCanvasElement>("map-canvas");
    this.renderer = new Renderer(canvas, this.model);
    new ResizeObserver(() => this.renderer.resize()).observe(canvas);
    attachCanvasInput(this.renderer, byId("cursor"), {
      active: () => this.goToOn,
      pick: (point) => void this.goTo(point),
    });
    this.renderer.onDrawn = () => this.afterDraw();

    this.worlds = new WorldPicker(this.api, {
      gallery: byTestId("world-gallery"),
      fileInput: byTestId("world-upload"),
      dropZone: byId("drop-zone"),
      dropText: byId("drop-text"),
      previewWrap: byId("preview-wrap"),
      preview: byId("upload-preview"),
      startHint: byId("start-hint"),
      resolution: byId("upload-resolution"),
      name: byId("upload-name"),
      submit: byId("upload-submit"),
      clearStart: byId("start-clear"),
      form: byId("upload-form"),
      error: byTestId("error"),
    });
    this.worlds.onSelect = (world) => this.selectWorld(world);
    this.replay = new LogReplay(this.api, {
      form: byId("replay-form"),
      file: byTestId("log-upload"),
      submit: byTestId("log-replay"),
      error: byTestId("log-error"),
    });
    this.replay.onReplay = (logId) => this.replayLog(logId);

    this.buttons.start.addEventListener("click", () => void this.run("start"));
    this.buttons.step.addEventListener("click", () => void this.run("step"));
    this.buttons.pause.addEventListener("click", () => void this.control("pause"));
    this.buttons.reset.addEventListener("click", () => void this.control("reset"));
    this.buttons.goTo.addEventListener("click", () => this.setGoToTool(!this.goToOn));
    this.fields.speed.addEventListener("change", () => void this.changeSpeed());
    const runSettings = [this.fields.policy, this.fields.particles, this.fields.maxSteps, this.fields.squareWalls];
    for (const field of runSettings) {
      field.addEventListener("input", () => this.updateButtons()); // other settings: a new run
    }
    this.fields.squareWalls.addEventListener("input", () => {
      this.wallsChosen = true;
    });
    byId("fit").addEventListener("click", () => this.renderer.fit());
    for (const layer of ["world", "truth", "odometry", "trajectory", "particles", "scan"] as const) {
      const box = byId<HTMLInputElement>(`layer-${layer}`);
      box.addEventListener("change", () => {
        this.renderer.layers[layer] = box.checked;
        this.renderer.invalidate();
      });
    }
    listenForKeys(
      window,
      () => this.session !== null && (this.settings?.policy === "teleop" || this.model.goal?.status === "driving"),
      (command) => this.teleop(command),
    );
    window.addEventListener("keydown", (event) => {
      if ((event.key === "f" || event.key === "F") && event.target === this.renderer.canvas) this.renderer.fit();
      if (event.key === "Escape" && this.goToOn) this.setGoToTool(false);
    });
    updateDownloads(this.downloads, null, false);
    this.ev3 = new Ev3Panel(this.api, {
      fields: byId("ev3-fields"),
      host: byTestId("ev3-host"),
      port: byId("ev3-port"),
      token: byId("ev3-token"),
      connect: byTestId("ev3-connect"),
      disconnect: byId("ev3-disconnect"),
      status: byId("ev3-status"),
      battery: byId("ev3-battery"),
      note: byId("ev3-note"),
      error: byTestId("ev3-error"),
    });
    this.ev3.onConnect = (target) => this.connectEv3(target);
    this.ev3.onDisconnect = async (id) => {
      if (this.session?.id === id && isActive(this.model.state)) {
        this.session = await this.api.control(id, "stop");
      }
    };
    this.updateButtons();
    this.renderer.start();
  }

  async init(): Promise<void> {
    void serverSupportsEv3().then((yes) => {
      if (yes) {
        this.ev3.setAvailable(
          true,
          "Runs ev3_agent on the brick (see ev3_agent/README.md); the policy, particles and step limit come from Run.",
        );
      }
    });
    const match = /session=([0-9a-f]+)/.exec(window.location.hash); // before a world is picked
    await this.worlds.load();
    if (match?.[1]) {
      try {
        const info = await this.api.getSession(match[1]);
        if (info.world_id) {
          const world = this.worlds.worlds.find((w) => w.id === info.world_id);
          if (world) this.worlds.select(world);
        }
        this.attach(info);
      } catch (error) {
        console.warn("the session in the link cannot be shown:", error);
        window.history.replaceState(null, "", window.location.pathname + window.location.search);
      }
    }
  }

  // ------------------------------------------------------------------ worlds

  private selectWorld(world: World): void {
    byId("empty-note").hidden = true;
    this.renderer.preview = {
      id: world.id,
      image_url: world.image_url,
      resolution_m: world.resolution_m,
      origin: world.origin,
      width_px: world.width_px,
      height_px: world.height_px,
      map_to_world: [0, 0, 0], // a simulated session maps in the world frame
    };
    this.renderer.previewStart = world.start;
    // Another world, or any world picked under a replay: the next run is a simulator run.
    if (this.session === null || this.session.world_id !== world.id || this.settings?.source === "log") {
      this.detach();
      this.renderer.view.userMoved = false;
      this.renderer.fit();
    }
    this.updateButtons();
  }

  // ----------------------------------------------------------------- sessions

  /** The Run panel's particles, step limit, speed and wall prior, which every kind of session takes. */
  private runFields(): { particles: number; max_steps: number; speed: number; rectilinear_walls: boolean } {
    return {
      particles: Math.round(Number(this.fields.particles.value) || 100),
      max_steps: Math.round(Number(this.fields.maxSteps.value) || 1000),
      speed: Number(this.fields.speed.value) || 0,
      rectilinear_walls: this.fields.squareWalls.checked,
    };
  }

  private wanted(): RunSettings | null {
    const world = this.worlds.selected;
    if (world === null) return null;
    return { source: "sim", world_id: world.id, policy: this.fields.policy.value as Policy, ...this.runFields() };
  }

  /** Whether the shown session can go on (rather than a new one be made) for these settings. */
  private reusable(wanted: RunSettings | null): boolean {
    const s = this.settings;
    if (this.session === null || s === null || !this.session.live) return false;
    if (!canGoOn(this.sessionState(), s.source)) return false;
    if (s.source !== "sim") return true; // a replay or a robot goes on whatever the Run panel says
    if (wanted === null) return false;
    return (
      s.world_id === wanted.world_id &&
      s.policy === wanted.policy &&
      s.particles === wanted.particles &&
      s.max_steps === wanted.max_steps &&
      s.rectilinear_walls === wanted.rectilinear_walls
    );
  }

  /** Start (or step) the session, creating one first when the settings call for a new one. */
  private async run(action: "start" | "step"): Promise<void> {
    const logId = this.replayAgainLogId();
    if (logId !== null) {
      await this.guard(() => this.replayLog(logId, action));
      return;
    }
    const wanted = this.wanted();
    if (wanted === null && !this.reusable(null)) {
      this.showSessionError("Pick a world first.");
      return;
    }
    await this.guard(async () => {
      if (wanted !== null && !this.reusable(wanted)) {
        const { id } = await this.api.createSession(wanted);
        const info = await this.api.getSession(id);
        this.attach(info);
      }
      const id = this.session?.id;
      if (id === undefined) return;
      const { speed } = this.runFields();
      if (this.settings?.source !== "ev3" && this.session?.settings.speed !== speed && action === "start") {
        await this.api.setSpeed(id, speed);
      }
      this.session = await this.api.control(id, action);
      this.updateButtons();
    });
  }

  /**
   * Replay an uploaded log as a new session with the Run panel's settings, and start (or step)
   * it. The wall prior is sent only if the user set the box: otherwise the server picks it by
   * the log's sensor (on for the EV3's, off for laser scanners).
   */
  private async replayLog(logId: string, action: "start" | "step" = "start"): Promise<void> {
    const { rectilinear_walls, ...fields } = this.runFields();
    const request: LogSessionRequest = {
      source: "log",
      log_id: logId,
      ...fields,
      ...(this.wallsChosen ? { rectilinear_walls } : {}),
    };
    const { id } = await this.api.createSession(request);
    const info = await this.api.getSession(id);
    const world = info.world_id ? this.worlds.worlds.find((w) => w.id === info.world_id) : undefined;
    if (world) this.worlds.select(world); // a simulator log: show its world under the map
    this.attach(info);
    this.session = await this.api.control(id, action);
    this.updateButtons();
  }

  /** The log of the shown replay once it has ended: Start and Step replay it again. */
  private replayAgainLogId(): string | null {
    if (this.settings?.source !== "log" || !this.session?.log_id) return null;
    const state = this.sessionState();
    return state === "finished" || state === "failed" ? this.session.log_id : null;
  }

  /** Create a session that drives a real EV3 with the Run panel's policy, and show it. */
  private async connectEv3(target: { host: string; port: number; token: string }): Promise<string> {
    const { particles, max_steps, rectilinear_walls } = this.runFields();
    const { id } = await this.api.createSession({
      source: "ev3",
      ...target,
      policy: (this.fields.policy.value as Policy) ?? "teleop",
      particles,
      max_steps,
      rectilinear_walls,
    });
    this.attach(await this.api.getSession(id));
    return id;
  }

  private async control(action: "pause" | "reset"): Promise<void> {
    const id = this.session?.id;
    if (id === undefined) return;
    await this.guard(async () => {
      this.session = await this.api.control(id, action);
      this.updateButtons();
    });
  }

  private async changeSpeed(): Promise<void> {
    const id = this.session?.id;
    if (id === undefined || !this.session?.live || this.settings?.source === "ev3") return;
    const { speed } = this.runFields();
    if (!isActive(this.sessionState())) return;
    // not behind the busy guard: a speed change must not be lost while a start is in flight
    try {
      this.session = await this.api.setSpeed(id, speed);
      if (this.settings !== null) this.settings.speed = speed;
    } catch (error) {
      this.showSessionError(error instanceof ApiError ? error.message : String(error));
    }
  }

  /** A teleop key: a command for a teleop session (the server cancels any goal first), and
   * for a session driven by another policy, the end of the drive to the goal. */
  private teleop(command: TeleopCommand): void {
    const id = this.session?.id;
    if (id === undefined) return;
    if (this.settings?.policy !== "teleop") {
      if (this.stream?.send({ type: "control", action: "cancel_goal" })) return;
      this.api.cancelGoal(id).catch((error: unknown) => this.showSessionError(String((error as Error).message)));
      return;
    }
    if (this.stream?.send({ type: "teleop", command })) return;
    this.api.teleop(id, command).catch((error: unknown) => this.showSessionError(String((error as Error).message)));
  }

  private setGoToTool(on: boolean): void {
    this.goToOn = on && !this.buttons.goTo.disabled;
    this.buttons.goTo.setAttribute("aria-pressed", String(this.goToOn));
    this.renderer.canvas.classList.toggle("picking", this.goToOn);
  }

  /** Send the robot to a point of the map frame (REST, so that a refusal says why at once). */
  private async goTo(point: { x: number; y: number }): Promise<void> {
    const id = this.session?.id;
    if (id === undefined || !this.session?.live || this.settings?.source === "log") {
      this.showSessionError("Start a simulated or EV3 session first; then pick where the robot should go.");
      return;
    }
    this.showSessionError(null);
    try {
      this.session = await this.api.goTo(id, point.x, point.y);
      this.updateButtons();
    } catch (error) {
      this.showSessionError(error instanceof ApiError ? `Cannot go there: ${error.message}` : String(error));
    }
  }

  /** Say when a goal turns out unreachable (the robot then does not move). */
  private tellGoal(): void {
    const goal = this.model.goal;
    const key = goal === null ? "" : `${goal.x},${goal.y},${goal.status}`;
    if (key === this.toldGoal) return;
    this.toldGoal = key;
    if (goal?.status === "unreachable") {
      this.showSessionError(`The robot cannot go there: ${goal.detail ?? "no path leads there"}.`);
    }
  }

  private async guard(work: () => Promise<void>): Promise<void> {
    if (this.busy) return;
    this.busy = true;
    this.updateButtons(); // disabled while a request is out: a click then would be dropped
    this.showSessionError(null);
    try {
      await work();
    } catch (error) {
      this.showSessionError(error instanceof ApiError ? error.message : String(error));
    } finally {
      this.busy = false;
      this.updateButtons();
    }
  }

  private showSessionError(message: string | null): void {
    this.sessionError.textContent = message ?? "";
    this.sessionError.hidden = message === null;
  }

  /** Show a session: open its stream (a snapshot first, then updates). */
  private attach(info: SessionInfo): void {
    this.detach();
    this.session = info;
    this.settings = {
      source: info.settings.source ?? (info.log_id ? "log" : "sim"),
      world_id: info.world_id ?? "",
      policy: (info.settings.policy ?? "explore") as Policy,
      particles: Number(info.settings.particles ?? 0),
      max_steps: Number(info.settings.max_steps ?? 0),
      speed: Number(info.settings.speed ?? 0),
      rectilinear_walls: info.settings.rectilinear_walls !== false,
    };
    this.showSpeed(this.settings.speed);
    this.model.reset(info.id);
    this.renderer.view.userMoved = false;
    window.history.replaceState(null, "", `#session=${info.id}`);
    const stream = new SessionStream(info.websocket_url, {
      frame: (frame) => this.onFrame(frame),
      state: (state) => this.onLink(state),
    });
    this.stream = stream;
    stream.open();
    updateDownloads(this.downloads, info.id, info.snapshot_at !== null, info.state !== "running");
    this.schedulePoll();
    if (this.settings.source === "ev3" && info.live) this.ev3.follow(info.id);
  }

  /** The Run panel shows the speed the shown session runs at (after a reload too). */
  private showSpeed(speed: number): void {
    const field = this.fields.speed;
    const value = String(speed);
    if (![...field.options].some((option) => option.value === value)) {
      field.add(new Option(`${speed}×`, value));
    }
    field.value = value;
  }

  private detach(): void {
    if (this.settings?.source === "ev3") this.ev3.follow(null);
    this.stream?.close();
    this.stream = null;
    this.session = null;
    this.settings = null;
    this.model.reset(null);
    updateDownloads(this.downloads, null, false);
    this.onLink({ kind: "idle" });
    if (this.pollTimer !== null) window.clearTimeout(this.pollTimer);
    this.pollTimer = null;
    this.awaitingFinalMap = false;
    if (window.location.hash.startsWith("#session=")) {
      window.history.replaceState(null, "", window.location.pathname + window.location.search);
    }
  }

  private onFrame(frame: Frame): void {
    if (frame.type === "error") {
      this.showSessionError(frame.meta.detail);
      return;
    }
    if (!this.model.apply(frame)) {
      // an update we cannot place: reconnect, which starts with a fresh snapshot
      this.stream?.drop();
    }
  }

  private onLink(state: LinkState): void {
    this.link.textContent = `stream: ${describeLink(state)}`;
    this.link.dataset["state"] = state.kind;
  }

  private schedulePoll(delayMs = SESSION_POLL_MS): void {
    if (this.pollTimer !== null) window.clearTimeout(this.pollTimer);
    this.pollTimer = window.setTimeout(() => void this.refreshSession(), delayMs);
  }

  /** Ask the REST record again (it says when the map files are there to download). */
  private async refreshSession(): Promise<void> {
    this.pollTimer = null;
    const id = this.session?.id;
    if (id === undefined) return;
    let again = false;
    try {
      const info = await this.api.getSession(id);
      if (this.session?.id !== id) return;
      this.session = info;
      // after a pause or the end, the final snapshot (all files) replaces the running one
      const pending = this.awaitingFinalMap && info.saving_map;
      if (!pending) this.awaitingFinalMap = false;
      const final = info.state !== "running" && !pending;
      updateDownloads(this.downloads, id, info.snapshot_at !== null, final);
      byId("downloads-hint").hidden = info.snapshot_at !== null;
      if (info.error) this.showSessionError(info.error);
      again = pending || info.snapshot_at === null || !isHalted(info.state);
    } catch {
      again = true; // the connection indicator already says when the server is gone
    }
    if (again && this.session?.id === id) this.schedulePoll(this.awaitingFinalMap ? 500 : SESSION_POLL_MS);
  }

  private afterDraw(): void {
    const model = this.model;
    if (model.seq === this.shownSeq && model.state === this.shownState) return;
    this.shownSeq = model.seq;
    const stateChanged = model.state !== this.shownState;
    this.shownState = model.state;
    showStats(document, formatStats(model.stats, this.settings?.max_steps ?? null, model.step));
    this.tellGoal();
    if (this.settings?.source === "ev3") this.ev3.showLink(model.stats.link_connected, model.stats.link_error);
    const label = stateLabel(model.state, model.stats.finish_reason);
    if (this.badge.textContent !== label) this.badge.textContent = label;
    if (stateChanged) {
      this.badge.dataset["state"] = model.state;
      this.updateButtons();
      if (isHalted(model.state) && this.session !== null) {
        // the final snapshot is written when the run pauses or ends: wait until its files are in
        this.awaitingFinalMap = true;
        updateDownloads(this.downloads, this.session.id, this.session.snapshot_at !== null, false);
        this.schedulePoll(300);
      }
    }
  }

  /** The shown session's state: the stream's, or the REST record's until the first frame. */
  private sessionState(): ShownState {
    if (this.session === null) return "none";
    return this.model.state === "connecting" ? this.session.state : this.model.state;
  }

  private updateButtons(): void {
    const state = this.sessionState();
    const s = buttonStates(state, this.worlds.selected !== null);
    const wanted = this.wanted();
    const again = this.replayAgainLogId() !== null;
    const fresh = again || (wanted !== null && !this.reusable(wanted) && state !== "running");
    this.buttons.start.disabled = this.busy || !(s.start || fresh);
    this.buttons.start.textContent = again ? "Replay again" : fresh && this.session !== null ? "New run" : s.startLabel;
    this.buttons.pause.disabled = this.busy || !s.pause;
    this.buttons.step.disabled = this.busy || !(s.step || fresh);
    this.buttons.reset.disabled = this.busy || !s.reset;
    const drivable = this.session !== null && this.session.live && this.settings?.source !== "log" && isActive(state);
    this.buttons.goTo.disabled = !drivable;
    if (!drivable && this.goToOn) this.setGoToTool(false);
  }

  /** The debug hook (see the module comment). */
  debugHook(): object {
    const app = this;
    return Object.freeze({
      get sessionId() {
        return app.model.sessionId;
      },
      get shownWorld() {
        return app.renderer.preview?.id ?? null;
      },
      get state() {
        return app.model.state;
      },
      get step() {
        return app.model.step;
      },
      get pose() {
        return app.model.pose ? [...app.model.pose] : null;
      },
      get truth() {
        return app.model.truth ? [...app.model.truth] : null;
      },
      get tileCount() {
        return app.model.tiles.size;
      },
      get occupiedCells() {
        return app.model.tiles.occupiedCells;
      },
      get framesReceived() {
        return app.stream?.framesReceived ?? 0;
      },
      get framesApplied() {
        return app.model.framesApplied;
      },
      get framesDrawn() {
        return app.renderer.framesDrawn;
      },
      get drawMs() {
        return app.renderer.drawMs;
      },
      get connection() {
        return app.stream?.state.kind ?? "idle";
      },
      get goal() {
        return app.model.goal ? { ...app.model.goal } : null;
      },
      get goalPathPoints() {
        return app.renderer.goalPathPoints;
      },
      get goalPathsDrawn() {
        return app.renderer.goalPathsDrawn;
      },
      get goToActive() {
        return app.goToOn;
      },
      screenOf(x: number, y: number): { x: number; y: number } {
        return app.renderer.mapToScreen({ x, y });
      },
      dropConnection(): void {
        app.stream?.drop();
      },
    });
  }
}

declare global {
  interface Window {
    __ev3slam?: object;
    __ev3slamBench?: object;
  }
}

watchHealth(byTestId("health"));
if (new URLSearchParams(window.location.search).has("bench")) {
  void import("./bench").then(({ runBench }) => runBench());
} else {
  const dashboard = new Dashboard();
  window.__ev3slam = dashboard.debugHook();
  void dashboard.init();
}
