/**
 * Entry point of the dashboard: wires the page's elements to their modules. The session shown is
 * the session controller's (session_controller.ts); the Run panel (run_panel.ts), the EV3 panel
 * (ev3.ts) and the map's tools act on it through the controller.
 *
 * Debug hook (read-only, for the end-to-end tests and for curious users in the console):
 * `window.__ev3slam` has getters `sessionId`, `shownWorld` (the world drawn under the map),
 * `state`, `step`, `pose` (best particle, map frame),
 * `truth`, `tileCount`, `occupiedCells`, `framesReceived`, `framesApplied`, `framesDrawn`,
 * `drawMs`, `connection` (the WebSocket state: idle, connecting, connected, waiting, closed),
 * `goal` (the last go-to goal: x, y, status, detail, remaining_m), `goalPathPoints` (points of
 * the planned path in the last drawn frame), `goalPathsDrawn` (frames drawn with one),
 * `goToActive` (the "Go to" tool is on), `measureActive`, `measurement` (the measuring tool's
 * distance_m, bearing_deg, dx_m, dy_m, or null), `linkLost` (the robot is drawn stale),
 * `screenOf(x, y)` (where a map-frame point lies on the canvas, CSS pixels from its top-left
 * corner), and one action, `dropConnection()`, which closes the WebSocket as a network failure
 * would (the dashboard then reconnects and resynchronises from the snapshot).
 *
 * Go to: with the "Go to" tool on (or with shift held), a tap on the map sends the robot there
 * (`go_to` in docs/protocol.md); another tap replaces the goal, a teleop key cancels it.
 * Measure: with the tool on, two taps give the distance and bearing between them; each tap
 * copies its coordinates.
 *
 * `?bench=1` runs the drawing benchmark instead of the app (see bench.ts).
 */

import { Api, ApiError, type Policy, type SessionInfo, type World } from "./api";
import { attachCanvasInput } from "./canvas_input";
import { listenForKeys, type TeleopCommand } from "./controls";
import { updateDownloads } from "./downloads";
import { Ev3Panel, serverSupportsEv3 } from "./ev3";
import { checkHealth, showHealth } from "./health";
import { coordinateText, describeMeasurement } from "./measure";
import { SessionModel } from "./model";
import { Renderer } from "./renderer";
import { LogReplay } from "./replay";
import { RunPanel } from "./run_panel";
import { SessionController } from "./session_controller";
import { isActive, stateLabel } from "./session_state";
import { formatStats, showStats } from "./stats";
import { describeLink, type LinkState, SessionStream } from "./stream";
import { browserSurfaces } from "./tile_cache";
import type { Point } from "./view";
import { WorldPicker } from "./worlds";

/** How often the connection indicator asks the server again. */
const HEALTH_POLL_MS = 10_000;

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

function setHash(hash: string | null): void {
  if (hash !== null) {
    window.history.replaceState(null, "", hash);
  } else if (window.location.hash.startsWith("#session=")) {
    window.history.replaceState(null, "", window.location.pathname + window.location.search);
  }
}

/** A tool that turns a tap on the map into an action. */
type MapTool = "go-to" | "measure" | null;

class Dashboard {
  readonly api = new Api();
  readonly model = new SessionModel(browserSurfaces);
  readonly renderer: Renderer;
  readonly controller: SessionController;
  readonly run: RunPanel;
  readonly worlds: WorldPicker;
  readonly ev3: Ev3Panel;
  readonly replay: LogReplay;
  private shownSeq = -2;
  private tool: MapTool = null;
  /** The goal whose outcome the page last told the user about (x, y and status). */
  private toldGoal = "";

  private readonly goToButton = byTestId<HTMLButtonElement>("go-to");
  private readonly measureButton = byTestId<HTMLButtonElement>("measure-tool");
  private readonly measureReadout = byId<HTMLElement>("measure-readout");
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
      active: () => this.tool !== null,
      pick: (point, shift) => this.pick(point, shift),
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

    this.controller = new SessionController(
      this.model,
      {
        getSession: (id) => this.api.getSession(id),
        openStream: (url, handlers) => new SessionStream(url, handlers),
        setTimeout: (work, delayMs) => window.setTimeout(work, delayMs),
        clearTimeout: (handle) => window.clearTimeout(handle),
        setHash,
      },
      {
        changed: () => this.run.update(),
        error: (message) => this.run.showError(message),
        link: (state) => this.showLink(state),
        downloads: (id, available, final) => {
          updateDownloads(this.downloads, id, available, final);
          byId("downloads-hint").hidden = id !== null && available;
        },
      },
    );
    this.run = new RunPanel(this.api, this.controller, this.worlds, {
      start: byTestId("start"),
      pause: byTestId("pause"),
      step: byTestId("step"),
      reset: byTestId("reset"),
      policy: byId("policy"),
      particles: byId("particles"),
      speed: byId("speed"),
      maxSteps: byId("max-steps"),
      squareWalls: byId("square-walls"),
      error: byTestId("session-error"),
    });
    this.run.onUpdate = () => this.updateTools();
    this.run.onShow = (info) => this.show(info);

    this.replay = new LogReplay(this.api, {
      form: byId("replay-form"),
      file: byTestId("log-upload"),
      submit: byTestId("log-replay"),
      error: byTestId("log-error"),
    });
    this.replay.onReplay = (logId) => this.run.guard(() => this.run.replayLog(logId));

    this.goToButton.addEventListener("click", () => this.setTool(this.tool === "go-to" ? null : "go-to"));
    this.measureButton.addEventListener("click", () => this.setTool(this.tool === "measure" ? null : "measure"));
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
      () =>
        this.controller.session !== null &&
        (this.controller.settings?.policy === "teleop" || this.model.goal?.status === "driving"),
      (command) => this.teleop(command),
    );
    window.addEventListener("keydown", (event) => {
      if ((event.key === "f" || event.key === "F") && event.target === this.renderer.canvas) this.renderer.fit();
      if (event.key === "Escape" && this.tool !== null) this.setTool(null);
    });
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
      if (this.controller.id === id && isActive(this.controller.state)) {
        this.controller.update(await this.api.control(id, "stop"));
      }
    };
    updateDownloads(this.downloads, null, false);
    this.run.update();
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
        this.show(info);
      } catch (error) {
        console.warn("the session in the link cannot be shown:", error);
        setHash(null);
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
    const { session, settings } = this.controller;
    if (session === null || session.world_id !== world.id || settings?.source === "log") {
      this.hide();
      this.renderer.view.userMoved = false;
      this.renderer.fit();
    }
    this.run.update();
  }

  // ----------------------------------------------------------------- sessions

  /** Show a session: its stream, its speed in the Run panel, its robot in the EV3 panel. */
  private show(info: SessionInfo): void {
    this.hide();
    this.controller.attach(info);
    this.renderer.view.userMoved = false;
    this.run.showSpeed(this.controller.settings?.speed ?? 0);
    if (this.controller.settings?.source === "ev3" && info.live) this.ev3.follow(info.id);
  }

  private hide(): void {
    if (this.controller.settings?.source === "ev3") this.ev3.follow(null);
    this.controller.detach();
  }

  /** Create a session that drives a real EV3 with the Run panel's policy, and show it. */
  private async connectEv3(target: { host: string; port: number; token: string }): Promise<string> {
    const { particles, max_steps, rectilinear_walls } = this.run.fields();
    const { id } = await this.api.createSession({
      source: "ev3",
      ...target,
      policy: (this.run.policy as Policy | undefined) ?? "teleop",
      particles,
      max_steps,
      rectilinear_walls,
    });
    this.show(await this.api.getSession(id));
    return id;
  }

  /** A teleop key: a command for a teleop session (the server cancels any goal first), and
   * for a session driven by another policy, the end of the drive to the goal. */
  private teleop(command: TeleopCommand): void {
    const id = this.controller.id;
    if (id === null) return;
    const fail = (error: unknown): void => this.run.showError(String((error as Error).message));
    if (this.controller.settings?.policy !== "teleop") {
      if (this.controller.send({ type: "control", action: "cancel_goal" })) return;
      this.api.cancelGoal(id).catch(fail);
      return;
    }
    if (this.controller.send({ type: "teleop", command })) return;
    this.api.teleop(id, command).catch(fail);
  }

  // ------------------------------------------------------------------- tools

  private setTool(tool: MapTool): void {
    if (tool === "go-to" && this.goToButton.disabled) tool = null;
    this.tool = tool;
    this.goToButton.setAttribute("aria-pressed", String(tool === "go-to"));
    this.measureButton.setAttribute("aria-pressed", String(tool === "measure"));
    this.renderer.canvas.classList.toggle("picking", tool !== null);
    if (tool !== "measure") {
      this.renderer.measureTool.clear();
      this.measureReadout.hidden = true;
      this.renderer.invalidate();
    }
  }

  private pick(point: Point, shift: boolean): void {
    if (this.tool === "measure" && !shift) {
      this.measureAt(point);
    } else if (this.tool === "go-to" || shift) {
      void this.goTo(point);
    }
  }

  /** A measuring tap: the point joins the measurement and its coordinates are copied. */
  private measureAt(point: Point): void {
    const tool = this.renderer.measureTool;
    tool.click(point);
    this.renderer.invalidate();
    const text = coordinateText(point);
    const result = tool.result();
    this.measureReadout.hidden = false;
    this.measureReadout.textContent = result === null ? `from ${text} — tap a second point` : describeMeasurement(result);
    navigator.clipboard?.writeText(text).then(
      () => {
        this.measureReadout.dataset["copied"] = text;
        this.measureReadout.title = `copied ${text}`;
      },
      () => undefined, // no clipboard access: the numbers are on screen
    );
  }

  /** Enable the tools that make sense for the shown session. */
  private updateTools(): void {
    const { session, settings } = this.controller;
    const drivable = session !== null && session.live && settings?.source !== "log" && isActive(this.controller.state);
    this.goToButton.disabled = !drivable;
    if (!drivable && this.tool === "go-to") this.setTool(null);
  }

  /** Send the robot to a point of the map frame (REST, so that a refusal says why at once). */
  private async goTo(point: Point): Promise<void> {
    const { session, settings } = this.controller;
    if (session === null || !session.live || settings?.source === "log") {
      this.run.showError("Start a simulated or EV3 session first; then pick where the robot should go.");
      return;
    }
    this.run.showError(null);
    try {
      this.controller.update(await this.api.goTo(session.id, point.x, point.y));
    } catch (error) {
      this.run.showError(error instanceof ApiError ? `Cannot go there: ${error.message}` : String(error));
    }
  }

  /** Say when a goal turns out unreachable (the robot then does not move). */
  private tellGoal(): void {
    const goal = this.model.goal;
    const key = goal === null ? "" : `${goal.x},${goal.y},${goal.status}`;
    if (key === this.toldGoal) return;
    this.toldGoal = key;
    if (goal?.status === "unreachable") {
      this.run.showError(`The robot cannot go there: ${goal.detail ?? "no path leads there"}.`);
    }
  }

  // ------------------------------------------------------------------ display

  private showLink(state: LinkState): void {
    this.link.textContent = `stream: ${describeLink(state)}`;
    this.link.dataset["state"] = state.kind;
  }

  private afterDraw(): void {
    const model = this.model;
    const stateChanged = this.controller.noticeState();
    if (model.seq === this.shownSeq && !stateChanged) return;
    this.shownSeq = model.seq;
    const settings = this.controller.settings;
    showStats(document, formatStats(model.stats, settings?.max_steps ?? null, model.step));
    this.tellGoal();
    if (settings?.source === "ev3") this.ev3.showLink(model.stats.link_connected, model.stats.link_error);
    const label = stateLabel(model.state, model.stats.finish_reason);
    if (this.badge.textContent !== label) this.badge.textContent = label;
    if (stateChanged) this.badge.dataset["state"] = model.state;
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
        return app.controller.stream?.framesReceived ?? 0;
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
        return app.controller.stream?.state.kind ?? "idle";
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
        return app.tool === "go-to";
      },
      get measureActive() {
        return app.tool === "measure";
      },
      get measurement() {
        const result = app.renderer.measureTool.result();
        return result === null ? null : { ...result };
      },
      get linkLost() {
        return app.renderer.linkLost;
      },
      screenOf(x: number, y: number): { x: number; y: number } {
        return app.renderer.mapToScreen({ x, y });
      },
      dropConnection(): void {
        app.controller.stream?.drop();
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
