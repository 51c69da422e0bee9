/**
 * The Run panel: policy, particles, speed, step limit and the wall prior, and Start, Pause, Step
 * and Reset. Start carries the shown session on when the settings still fit it, else makes a new
 * run; after a replay has ended it replays the same log again. Acts through the session
 * controller; the panel holds no session of its own.
 */

import { type Api, ApiError, type LogSessionRequest, type Policy, type SessionInfo, type World } from "./api";
import { buttonStates } from "./controls";
import type { RunSettings, SessionController } from "./session_controller";
import { canGoOn, isActive } from "./session_state";

export interface RunPanelUi {
  start: HTMLButtonElement;
  pause: HTMLButtonElement;
  step: HTMLButtonElement;
  reset: HTMLButtonElement;
  policy: HTMLSelectElement;
  particles: HTMLInputElement;
  speed: HTMLSelectElement;
  maxSteps: HTMLInputElement;
  squareWalls: HTMLInputElement;
  error: HTMLElement;
}

/** What the Run panel needs of the world picker. */
export interface WorldChoice {
  readonly selected: World | null;
  readonly worlds: readonly World[];
  select(world: World): void;
}

/** The fields every kind of session takes. */
export interface RunFields {
  particles: number;
  max_steps: number;
  speed: number;
  rectilinear_walls: boolean;
}

export class RunPanel {
  private busy = false;
  /** The user set the wall-prior box: replays send it (else the server picks it by the sensor). */
  private wallsChosen = false;
  /** Called after the buttons were updated (the page's other controls follow the state). */
  onUpdate: () => void = () => undefined;
  /** Show a session the panel made (the dashboard attaches it and resets the view). */
  onShow: (info: SessionInfo) => void = (info) => this.controller.attach(info);

  constructor(
    private readonly api: Api,
    private readonly controller: SessionController,
    private readonly worlds: WorldChoice,
    private readonly ui: RunPanelUi,
  ) {
    ui.start.addEventListener("click", () => void this.run("start"));
    ui.step.addEventListener("click", () => void this.run("step"));
    ui.pause.addEventListener("click", () => void this.control("pause"));
    ui.reset.addEventListener("click", () => void this.control("reset"));
    ui.speed.addEventListener("change", () => void this.changeSpeed());
    for (const field of [ui.policy, ui.particles, ui.maxSteps, ui.squareWalls]) {
      field.addEventListener("input", () => this.update()); // other settings: a new run
    }
    ui.squareWalls.addEventListener("input", () => {
      this.wallsChosen = true;
    });
  }

  get policy(): Policy {
    return this.ui.policy.value as Policy;
  }

  /** The particles, step limit, speed and wall prior, which every kind of session takes. */
  fields(): RunFields {
    return {
      particles: Math.round(Number(this.ui.particles.value) || 100),
      max_steps: Math.round(Number(this.ui.maxSteps.value) || 1000),
      speed: Number(this.ui.speed.value) || 0,
      rectilinear_walls: this.ui.squareWalls.checked,
    };
  }

  private wanted(): RunSettings | null {
    const world = this.worlds.selected;
    if (world === null) return null;
    return { source: "sim", world_id: world.id, policy: this.policy, ...this.fields() };
  }

  /** Whether the shown session can go on (rather than a new one be made) for these settings. */
  private reusable(wanted: RunSettings | null): boolean {
    const { session, settings: s } = this.controller;
    if (session === null || s === null || !session.live) return false;
    if (!canGoOn(this.controller.state, s.source)) return false;
    if (s.source !== "sim") return true; // a replay or a robot goes on whatever the panel says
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
  async run(action: "start" | "step"): Promise<void> {
    const logId = this.replayAgainLogId();
    if (logId !== null) {
      await this.guard(() => this.replayLog(logId, action));
      return;
    }
    const wanted = this.wanted();
    if (wanted === null && !this.reusable(null)) {
      this.showError("Pick a world first.");
      return;
    }
    await this.guard(async () => {
      if (wanted !== null && !this.reusable(wanted)) {
        const { id } = await this.api.createSession(wanted);
        this.onShow(await this.api.getSession(id));
      }
      const { session, settings } = this.controller;
      if (session === null) return;
      const { speed } = this.fields();
      if (settings?.source !== "ev3" && session.settings.speed !== speed && action === "start") {
        await this.api.setSpeed(session.id, speed);
      }
      this.controller.update(await this.api.control(session.id, action));
    });
  }

  /**
   * Replay an uploaded log as a new session with the panel's settings, and start (or step) it.
   * The wall prior is sent only if the user set the box: otherwise the server picks it by the
   * log's sensor (on for the EV3's, off for laser scanners).
   */
  async replayLog(logId: string, action: "start" | "step" = "start"): Promise<void> {
    const { rectilinear_walls, ...fields } = this.fields();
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
    this.onShow(info);
    this.controller.update(await this.api.control(id, action));
  }

  /** The log of the shown replay once it has ended: Start and Step replay it again. */
  private replayAgainLogId(): string | null {
    const { session, settings } = this.controller;
    if (settings?.source !== "log" || !session?.log_id) return null;
    const state = this.controller.state;
    return state === "finished" || state === "failed" ? session.log_id : null;
  }

  private async control(action: "pause" | "reset"): Promise<void> {
    const id = this.controller.id;
    if (id === null) return;
    await this.guard(async () => {
      this.controller.update(await this.api.control(id, action));
    });
  }

  private async changeSpeed(): Promise<void> {
    const { session, settings } = this.controller;
    if (session === null || !session.live || settings?.source === "ev3") return;
    if (!isActive(this.controller.state)) return;
    // not behind the busy guard: a speed change must not be lost while a start is in flight
    try {
      this.controller.update(await this.api.setSpeed(session.id, this.fields().speed));
    } catch (error) {
      this.showError(error instanceof ApiError ? error.message : String(error));
    }
  }

  /** One request at a time: the buttons are disabled while one is out (a click would be lost). */
  async guard(work: () => Promise<void>): Promise<void> {
    if (this.busy) return;
    this.busy = true;
    this.update();
    this.showError(null);
    try {
      await work();
    } catch (error) {
      this.showError(error instanceof ApiError ? error.message : String(error));
    } finally {
      this.busy = false;
      this.update();
    }
  }

  showError(message: string | null): void {
    this.ui.error.textContent = message ?? "";
    this.ui.error.hidden = message === null;
  }

  /** The speed the shown session runs at (after a reload too). */
  showSpeed(speed: number): void {
    const field = this.ui.speed;
    const value = String(speed);
    if (![...field.options].some((option) => option.value === value)) {
      field.add(new Option(`${speed}×`, value));
    }
    field.value = value;
  }

  /** Enable and label the buttons for the shown session's state and the panel's settings. */
  update(): void {
    const state = this.controller.state;
    const s = buttonStates(state, this.worlds.selected !== null);
    const wanted = this.wanted();
    const again = this.replayAgainLogId() !== null;
    const fresh = again || (wanted !== null && !this.reusable(wanted) && state !== "running");
    const ui = this.ui;
    ui.start.disabled = this.busy || !(s.start || fresh);
    ui.start.textContent = again
      ? "Replay again"
      : fresh && this.controller.session !== null
        ? "New run"
        : s.startLabel;
    ui.pause.disabled = this.busy || !s.pause;
    ui.step.disabled = this.busy || !(s.step || fresh);
    ui.reset.disabled = this.busy || !s.reset;
    this.onUpdate();
  }
}
