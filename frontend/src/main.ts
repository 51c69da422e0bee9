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
 * `viewScale` (CSS pixels per metre), `scrubPose` (the robot drawn at the step the time
 * slider picked, or null at the latest), `screenOf(x, y)` (where a map-frame point lies on the canvas, CSS pixels from its top-left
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
import { isFormField, type TeleopCommand } from "./controls";
import { attachDrivePad, describeDriving, HoldToDrive, listenForDriveKeys } from "./drive";
import { updateDownloads } from "./downloads";
import { attachDisclosure, attachDrawer, type Drawer } from "./drawer";
import { Ev3Panel, type Ev3Target, serverSupportsEv3 } from "./ev3";
import { checkHealth, showHealth } from "./health";
import { coordinateText, describeMeasurement } from "./measure";
import { Polyline, SessionModel } from "./model";
import { Renderer } from "./renderer";
import { PlotsPanel } from "./plots";
import { LogReplay } from "./replay";
import { RunPanel } from "./run_panel";
import { SessionController } from "./session_controller";
import { SessionsPanel } from "./sessions_panel";
import { isActive, isHalted, type ShownState, stateLabel } from "./session_state";
import { formatStats, showStats } from "./stats";
import { describeLink, type LinkState, SessionStream } from "./stream";
import { browserSurfaces } from "./tile_cache";
import { pathUpTo, poseAt, TimeSlider, truthUpTo } from "./time_slider";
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
  readonly sessions: SessionsPanel;
  readonly drawer: Drawer;
  readonly plots: PlotsPanel;
  readonly slider: TimeSlider;
  private shownSeq = -2;
  /** The state the page last acted on (stale errors clear when it changes). */
  private lastState: ShownState = "none";
  private tool: MapTool = null;
  private readonly drive: HoldToDrive;
  /** When the last frame's teleop report came: its busy time counts on from there. */
  private teleopSeenAt = 0;
  /** The goal whose outcome the page last told the user about (x, y and status). */
  private toldGoal = "";

  private readonly goToButton = byTestId<HTMLButtonElement>("go-to");
  private readonly measureButton = byTestId<HTMLButtonElement>("measure-tool");
  private readonly measureReadout = byId<HTMLElement>("measure-readout");
  private readonly drivePad = byTestId<HTMLElement>("drive-pad");
  private readonly linkBanner = byTestId<HTMLElement>("link-banner");
  private readonly driveStatus = byTestId<HTMLElement>("drive-status");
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
        changed: () => {
          this.run.update();
          this.sessions.markShown(this.controller.id);
        },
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

    this.sessions = new SessionsPanel(
      this.api,
      {
        panel: byTestId("sessions-panel"),
        list: byId("session-list"),
        count: byId("session-count"),
        deleteFinished: byTestId("sessions-delete-finished"),
        error: byTestId("sessions-error"),
      },
      () => this.worlds.worlds,
    );
    this.sessions.onOpen = (info) => {
      this.drawer.close(); // on a phone: show the map it opened
      this.open(info);
    };
    this.sessions.onDeleted = (id) => {
      if (this.controller.id === id) this.hide();
    };

    this.plots = new PlotsPanel(byTestId("plots"), this.api);
    this.slider = new TimeSlider(byId("time-slider"));
    this.plots.onHistory = (history) => this.slider.load(history);
    this.plots.onSeek = (step) => this.slider.seek(step);
    this.slider.onScrub = (step, index, atEnd) => this.scrubTo(atEnd ? null : index, step);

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
    const drive = new HoldToDrive((command) => this.teleop(command), {
      setTimeout: (work, delayMs) => window.setTimeout(work, delayMs),
      clearTimeout: (handle) => window.clearTimeout(handle),
    });
    this.drive = drive;
    listenForDriveKeys(
      window,
      () =>
        this.controller.session !== null &&
        (this.controller.settings?.policy === "teleop" || this.model.goal?.status === "driving"),
      drive,
    );
    attachDrivePad(
      {
        forward: byTestId("drive-forward"),
        back: byTestId("drive-back"),
        left: byTestId("drive-left"),
        right: byTestId("drive-right"),
        stop: byTestId("drive-stop"),
      },
      drive,
    );
    this.drawer = attachDrawer(byTestId("drawer-toggle"), byTestId("drawer-close"), byId("drawer-backdrop"), document.body);
    attachDisclosure(byId("layers-toggle"), byId("layer-toggles").parentElement as HTMLElement, "show-layers");
    const shortcuts = byTestId<HTMLDialogElement>("shortcuts");
    window.addEventListener("keydown", (event) => {
      if ((event.key === "f" || event.key === "F") && event.target === this.renderer.canvas) this.renderer.fit();
      if (event.key === "Escape" && this.tool !== null) this.setTool(null);
      if (event.key === "?" && !isFormField(event.target) && !shortcuts.open) shortcuts.showModal();
    });
    this.ev3 = new Ev3Panel(this.api, {
      fields: byId("ev3-fields"),
      host: byTestId("ev3-host"),
      port: byId("ev3-port"),
      token: byId("ev3-token"),
      autoResume: byTestId("ev3-auto-resume"),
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
    window.setInterval(() => {
      if (!this.drivePad.hidden && this.model.stats.teleop?.playing) this.showDriving();
    }, 250);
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
    void this.sessions.refresh();
    if (match?.[1]) {
      try {
        this.open(await this.api.getSession(match[1]));
      } catch (error) {
        console.warn("the session in the link cannot be shown:", error);
        setHash(null);
      }
    }
  }

  /** Show a session from the link or the sessions panel, over its world if it has one. */
  private open(info: SessionInfo): void {
    const world = info.world_id ? this.worlds.worlds.find((w) => w.id === info.world_id) : undefined;
    if (world && this.worlds.selected?.id !== world.id) {
      this.hide(); // picking the world must not let go of the session being opened
      this.worlds.select(world);
    }
    this.show(info);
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
    void this.sessions.refresh();
    this.showPlots();
  }

  private hide(): void {
    if (this.controller.settings?.source === "ev3") this.ev3.follow(null);
    this.controller.detach();
    this.plots.hide();
    this.slider.clear();
    this.scrubTo(null);
    byId("plots-hint").hidden = false;
  }

  /** The plots follow the shown session: growing while it runs, whole once it has ended. */
  private showPlots(): void {
    const session = this.controller.session;
    if (session === null) return;
    const state = this.controller.state;
    byId("plots-hint").hidden = true;
    void this.plots.show(session.id, session.live && state !== "finished" && state !== "failed");
  }

  /**
   * Show the map at a step picked on the time slider: the paths up to it and the robot where it
   * was (the tiles stay the latest map; no map per step is kept). `index` null: the latest step.
   */
  private scrubTo(index: number | null, step: number | null = null): void {
    this.plots.setCursor(index === null ? null : step);
    if (index === null) {
      this.renderer.scrub = null;
    } else {
      const history = this.plots.history;
      const trajectory = new Polyline();
      const truthPath = new Polyline();
      const path = pathUpTo(history, index);
      for (let i = 0; i + 1 < path.length; i += 2) trajectory.push(path[i] as number, path[i + 1] as number);
      const truth = truthUpTo(history, index);
      for (let i = 0; i + 1 < truth.length; i += 2) truthPath.push(truth[i] as number, truth[i + 1] as number);
      this.renderer.scrub = { trajectory, truthPath, pose: poseAt(history, index) };
    }
    this.renderer.invalidate();
  }

  /** Create a session that drives a real EV3 with the Run panel's policy, and show it. */
  private async connectEv3(target: Ev3Target): Promise<string> {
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
    const teleop = drivable && settings?.policy === "teleop";
    this.drivePad.hidden = !teleop;
    if (!teleop) this.drive.cancel();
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
    this.teleopSeenAt = performance.now();
    if (model.step !== null && !isHalted(model.state)) this.plots.onStep(model.step, model.stats, model.pose, model.truth);
    this.showDriving();
    if (settings?.source === "ev3") this.ev3.showLink(model.stats.link_connected, model.stats.link_error);
    const lost = this.showRobotLink();
    const label = stateLabel(model.state, model.stats.finish_reason) + (lost && model.state === "running" ? " · link lost" : "");
    if (this.badge.textContent !== label) this.badge.textContent = label;
    this.badge.dataset["linkLost"] = String(lost);
    if (stateChanged) {
      this.badge.dataset["state"] = model.state;
      // What was wrong before a change of state is stale now (an error of the new state comes
      // with its record); the first frame of a session shown is no change.
      if (this.lastState !== "connecting" && this.lastState !== "none") {
        this.run.showError(this.controller.session?.state === model.state ? this.controller.session.error : null);
        this.ev3.clearError();
      }
      this.lastState = model.state;
      void this.sessions.refresh();
      this.showPlots();
    }
  }

  /** The drive pad's line: the command playing (its busy time counted on between frames), the next. */
  private showDriving(): void {
    const report = this.model.stats.teleop;
    const busy = report?.playing ? report.busy_s + (performance.now() - this.teleopSeenAt) / 1000 : 0;
    const text = describeDriving(report ? { ...report, busy_s: busy } : report);
    if (this.driveStatus.textContent !== text) this.driveStatus.textContent = text;
  }

  /**
   * A lost robot link shows where the eye is: a banner over the map and the robot drawn stale.
   * Returns whether the link is lost.
   */
  private showRobotLink(): boolean {
    const model = this.model;
    const ev3 = this.controller.settings?.source === "ev3" && this.controller.session?.live === true;
    const lost = ev3 && (model.state === "disconnected" || model.stats.link_connected === false);
    if (this.renderer.linkLost !== lost) {
      this.renderer.linkLost = lost;
      this.renderer.invalidate();
    }
    const why = model.stats.link_error ? `: ${model.stats.link_error}` : "";
    const text = !lost
      ? ""
      : model.state === "disconnected"
        ? `Robot link lost${why}. The session goes on by itself when the link is back (or press Resume).`
        : `Robot link lost${why}. Reconnecting…`;
    if (this.linkBanner.textContent !== text) this.linkBanner.textContent = text;
    this.linkBanner.hidden = !lost;
    return lost;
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
      get viewScale() {
        return app.renderer.view.scale;
      },
      get scrubPose() {
        const pose = app.renderer.scrub?.pose;
        return pose ? [...pose] : null;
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
