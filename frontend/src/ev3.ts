/**
 * The EV3 panel: host, port and token of the brick's agent (ev3_agent, docs/ev3_protocol.md),
 * connect and disconnect, status and battery. Connecting creates an EV3 session on the server
 * (POST /api/sessions with "source": "ev3"), which the rest of the dashboard then shows and
 * controls like any other; disconnecting stops it (its map still downloads).
 */

import { type Api, ApiError, type RobotStatus } from "./api";

/** Shown while the server has no EV3 link (an older server). */
export const EV3_UNAVAILABLE =
  "The EV3 link arrives with the EV3 agent; see ev3_agent/README.md.";

export interface Ev3Ui {
  fields: HTMLFieldSetElement;
  host: HTMLInputElement;
  port: HTMLInputElement;
  token: HTMLInputElement;
  autoResume: HTMLInputElement;
  connect: HTMLButtonElement;
  disconnect: HTMLButtonElement;
  status: HTMLElement;
  battery: HTMLElement;
  note: HTMLElement;
  error: HTMLElement;
}

export interface Ev3Target {
  host: string;
  port: number;
  token: string;
  /** Run on by itself when a lost link is back. */
  auto_resume?: boolean;
}

/** Check the fields; a message in words, or the target. */
export function readTarget(host: string, port: string, token: string): Ev3Target | string {
  const h = host.trim();
  if (h === "") return "Enter the brick's address, e.g. 192.168.0.42 or ev3dev.local.";
  if (/\s/.test(h)) return "The address has spaces in it.";
  const p = Number(port);
  if (!Number.isInteger(p) || p < 1 || p > 65535) return "The port is a whole number from 1 to 65535 (the agent's default is 8765).";
  if (token === "") return "Enter the agent's token (ev3_agent's --token or EV3_AGENT_TOKEN).";
  return { host: h, port: p, token };
}

export function describeRobot(status: RobotStatus): { status: string; battery: string } {
  const where = `${status.host}:${status.port}`;
  let text = status.connected ? `connected to ${where}` : `link down (${where})`;
  if (!status.connected && status.last_error) text += `: ${status.last_error}`;
  if (status.hardware) text += ` · ${status.hardware}`;
  const battery = status.battery_v === null ? "–" : `${status.battery_v.toFixed(2)} V`;
  return { status: text, battery };
}

/** Whether the server's OpenAPI schema offers EV3 sessions. */
export async function serverSupportsEv3(fetchFn: typeof fetch = globalThis.fetch.bind(globalThis)): Promise<boolean> {
  try {
    const response = await fetchFn("/openapi.json");
    if (!response.ok) return false;
    const text = await response.text();
    return text.includes("/api/sessions/{session_id}/robot");
  } catch {
    return false;
  }
}

const POLL_MS = 5_000;

export class Ev3Panel {
  private sessionId: string | null = null;
  private timer: number | null = null;
  /** Create and attach an EV3 session (the dashboard does it); resolves to its id. */
  onConnect: (target: Ev3Target) => Promise<string> = () => Promise.reject(new Error("not wired"));
  /** Stop the EV3 session. */
  onDisconnect: (sessionId: string) => Promise<void> = () => Promise.resolve();

  constructor(
    private readonly api: Api,
    private readonly ui: Ev3Ui,
  ) {
    ui.connect.addEventListener("click", () => void this.connect());
    ui.disconnect.addEventListener("click", () => void this.disconnect());
    this.setAvailable(false, EV3_UNAVAILABLE);
  }

  setAvailable(available: boolean, note: string): void {
    this.ui.fields.disabled = !available;
    this.ui.fields.title = available ? "" : note;
    this.ui.note.textContent = note;
    this.ui.status.textContent = available ? "not connected" : "not available";
    this.updateButtons();
  }

  /** The session's state changed: an error from before it is stale. */
  clearError(): void {
    this.showError(null);
  }

  private showError(message: string | null): void {
    this.ui.error.textContent = message ?? "";
    this.ui.error.hidden = message === null;
  }

  private updateButtons(): void {
    const connected = this.sessionId !== null;
    this.ui.connect.disabled = connected;
    this.ui.disconnect.disabled = !connected;
    for (const input of [this.ui.host, this.ui.port, this.ui.token]) input.readOnly = connected;
    this.ui.autoResume.disabled = connected;
  }

  private async connect(): Promise<void> {
    const target = readTarget(this.ui.host.value, this.ui.port.value, this.ui.token.value);
    if (typeof target === "string") {
      this.showError(target);
      return;
    }
    this.showError(null);
    this.ui.connect.disabled = true;
    this.ui.status.textContent = `connecting to ${target.host}:${target.port}…`;
    try {
      const id = await this.onConnect({ ...target, auto_resume: this.ui.autoResume.checked });
      this.follow(id);
    } catch (error) {
      this.ui.status.textContent = "not connected";
      this.showError(error instanceof ApiError || error instanceof Error ? error.message : String(error));
    } finally {
      this.updateButtons();
    }
  }

  /** Show the robot of an EV3 session (also after a page reload); null: none any more. */
  follow(sessionId: string | null): void {
    if (this.timer !== null) window.clearTimeout(this.timer);
    this.timer = null;
    this.sessionId = sessionId;
    this.updateButtons();
    if (sessionId === null) {
      this.ui.battery.textContent = "–";
      return;
    }
    void this.poll();
  }

  private async poll(): Promise<void> {
    const id = this.sessionId;
    if (id === null) return;
    if (this.timer !== null) window.clearTimeout(this.timer);
    this.timer = null;
    try {
      const status = await this.api.robotStatus(id);
      if (this.sessionId !== id) return;
      const text = describeRobot(status);
      this.ui.status.textContent = text.status;
      this.ui.battery.textContent = text.battery;
    } catch (error) {
      if (this.sessionId !== id) return;
      this.ui.status.textContent = error instanceof Error ? error.message : String(error);
      if (error instanceof ApiError && (error.status === 404 || error.status === 409)) {
        this.follow(null);
        return;
      }
    }
    this.timer = window.setTimeout(() => void this.poll(), POLL_MS);
  }

  /** The link state as the session's frames report it (quicker than asking the brick). */
  showLink(connected: boolean | null | undefined, error: string | null | undefined): void {
    if (this.sessionId === null || connected === null || connected === undefined) return;
    const text = this.ui.status.textContent ?? "";
    if (!connected) {
      this.ui.status.textContent = `link down${error ? `: ${error}` : ""} — reconnecting…`;
    } else if (text.startsWith("link down")) {
      void this.poll();
    }
  }

  private async disconnect(): Promise<void> {
    const id = this.sessionId;
    if (id === null) return;
    this.showError(null);
    try {
      await this.onDisconnect(id);
    } catch (error) {
      this.showError(error instanceof Error ? error.message : String(error));
    }
    this.follow(null);
    this.ui.status.textContent = "disconnected (the session is stopped; its map downloads)";
  }
}
