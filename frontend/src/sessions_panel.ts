/**
 * The sessions panel: every session the server holds, each with a thumbnail of its map, where
 * it comes from, its state and why, its steps and age; open one (the view attaches to it and
 * the URL follows), pause or stop it, delete it (a second click confirms), and delete every
 * finished one. It is how sessions that no tab shows any more are found and let go, and how
 * the running-sessions limit is cleared from the page.
 */

import { type Api, ApiError, type SessionInfo, type World } from "./api";
import { isActive, type SessionState } from "./session_state";

/** How often the list is asked again while the page is visible. */
export const SESSIONS_POLL_MS = 4_000;
/** How long a first click on Delete waits for the second that confirms it. */
export const CONFIRM_MS = 4_000;

export interface SessionsPanelUi {
  panel: HTMLElement;
  list: HTMLElement;
  count: HTMLElement;
  deleteFinished: HTMLButtonElement;
  error: HTMLElement;
}

/** "12 s", "5 min", "3 h", "2 d": how long ago, at a glance. */
export function formatAge(seconds: number): string {
  const s = Math.max(0, Math.floor(seconds));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min`;
  if (s < 86_400) return `${Math.floor(s / 3600)} h`;
  return `${Math.floor(s / 86_400)} d`;
}

/** What the session runs on, in words: the world's name, the replayed log, the robot's address. */
export function describeSource(info: SessionInfo, worlds: readonly World[]): string {
  const source = info.source ?? info.settings.source ?? (info.log_id ? "log" : "sim");
  if (source === "ev3") {
    const host = info.settings.ev3_host ?? "EV3";
    return `EV3 ${host}${info.settings.ev3_port ? `:${info.settings.ev3_port}` : ""}`;
  }
  if (source === "log") return `replay of ${info.log_id ?? "a log"}`;
  const world = worlds.find((w) => w.id === info.world_id);
  return `simulator · ${world?.name ?? info.world_id ?? "?"}`;
}

/** Which buttons a row offers in a state: pause while running, stop while the run can go on. */
export function rowActions(state: SessionState, live: boolean): { pause: boolean; stop: boolean } {
  return { pause: live && state === "running", stop: live && isActive(state) };
}

/** Whether the server can draw a thumbnail yet: a map (a step taken), or a simulator's world. */
export function hasPicture(info: SessionInfo): boolean {
  return info.steps > 0 || (info.source ?? info.settings.source) === "sim";
}

export class SessionsPanel {
  sessions: SessionInfo[] = [];
  /** The session the view shows (its row is marked). */
  shownId: string | null = null;
  onOpen: (info: SessionInfo) => void = () => undefined;
  /** Called after a session was deleted (the view lets it go if it showed it). */
  onDeleted: (id: string) => void = () => undefined;
  private timer: number | null = null;
  private readonly rows = new Map<string, HTMLElement>();

  constructor(
    private readonly api: Api,
    private readonly ui: SessionsPanelUi,
    private readonly worlds: () => readonly World[],
  ) {
    ui.deleteFinished.addEventListener("click", () => void this.deleteFinished());
    document.addEventListener("visibilitychange", () => {
      if (!document.hidden) void this.refresh();
    });
  }

  /** Load the list now and keep it fresh while the page is visible. */
  async refresh(): Promise<void> {
    if (this.timer !== null) window.clearTimeout(this.timer);
    this.timer = null;
    try {
      this.sessions = await this.api.listSessions();
      this.render();
      this.showError(null);
    } catch (error) {
      if (!(error instanceof ApiError && error.status === 401)) this.showError(messageOf(error));
    }
    if (!document.hidden) this.timer = window.setTimeout(() => void this.refresh(), SESSIONS_POLL_MS);
  }

  /** Mark the shown session's row. */
  markShown(id: string | null): void {
    this.shownId = id;
    for (const [rowId, row] of this.rows) row.classList.toggle("shown", rowId === id);
  }

  private showError(message: string | null): void {
    this.ui.error.textContent = message ?? "";
    this.ui.error.hidden = message === null;
  }

  private render(): void {
    const list = this.ui.list;
    const newestFirst = [...this.sessions].reverse();
    const running = this.sessions.filter((s) => s.state === "running").length;
    const finished = this.sessions.filter((s) => s.state === "finished").length;
    this.ui.count.textContent = `${this.sessions.length} · ${running} running`;
    this.ui.deleteFinished.disabled = finished === 0;
    this.ui.deleteFinished.textContent = finished > 0 ? `Delete ${finished} finished` : "Delete finished";
    const keep = new Set(newestFirst.map((s) => s.id));
    for (const [id, row] of this.rows) {
      if (!keep.has(id)) {
        row.remove();
        this.rows.delete(id);
      }
    }
    if (newestFirst.length === 0) {
      list.replaceChildren(paragraph("muted", "No sessions yet: pick a world and press Start."));
      return;
    }
    list.querySelector(":scope > p")?.remove();
    newestFirst.forEach((info, index) => {
      const row = this.rows.get(info.id) ?? this.makeRow(info.id);
      this.fillRow(row, info);
      if (list.children[index] !== row) list.insertBefore(row, list.children[index] ?? null);
    });
  }

  private makeRow(id: string): HTMLElement {
    const row = document.createElement("li");
    row.className = "session-row";
    row.setAttribute("data-testid", "session-row");
    row.dataset["sessionId"] = id;
    row.innerHTML = `
      <img class="session-thumb" alt="" width="64" height="48" loading="lazy" />
      <div class="session-text">
        <div class="session-title"></div>
        <div class="session-meta"><span class="state-badge"></span> <span class="session-reason"></span></div>
        <div class="session-numbers muted"></div>
      </div>
      <div class="session-actions">
        <button type="button" data-testid="session-open">Open</button>
        <button type="button" data-testid="session-pause">Pause</button>
        <button type="button" data-testid="session-stop">Stop</button>
        <button type="button" class="danger" data-testid="session-delete">Delete</button>
      </div>`;
    const thumb = row.querySelector("img") as HTMLImageElement;
    thumb.addEventListener("error", () => thumb.classList.add("none"));
    thumb.addEventListener("load", () => thumb.classList.remove("none"));
    const button = (testId: string): HTMLButtonElement =>
      row.querySelector(`[data-testid="${testId}"]`) as HTMLButtonElement;
    button("session-open").addEventListener("click", () => {
      const info = this.sessions.find((s) => s.id === id);
      if (info) this.onOpen(info);
    });
    button("session-pause").addEventListener("click", () => void this.act(id, "pause"));
    button("session-stop").addEventListener("click", () => void this.act(id, "stop"));
    const remove = button("session-delete");
    remove.addEventListener("click", () => {
      if (remove.dataset["confirm"] === "yes") {
        void this.remove(id);
        return;
      }
      remove.dataset["confirm"] = "yes";
      remove.textContent = "Sure? Delete";
      window.setTimeout(() => {
        delete remove.dataset["confirm"];
        remove.textContent = "Delete";
      }, CONFIRM_MS);
    });
    this.rows.set(id, row);
    return row;
  }

  private fillRow(row: HTMLElement, info: SessionInfo): void {
    row.dataset["state"] = info.state;
    row.classList.toggle("shown", info.id === this.shownId);
    const set = (selector: string, text: string): void => {
      const element = row.querySelector(selector) as HTMLElement;
      if (element.textContent !== text) element.textContent = text;
    };
    set(".session-title", describeSource(info, this.worlds()));
    const badge = row.querySelector(".state-badge") as HTMLElement;
    badge.dataset["state"] = info.state;
    set(".state-badge", info.state);
    set(".session-reason", info.reason ?? (info.state === "finished" ? (info.finish_reason ?? "") : ""));
    const age = info.created ? formatAge(Date.now() / 1000 - info.created) : "";
    const viewers = info.viewers ? ` · ${info.viewers} watching` : "";
    set(".session-numbers", `${info.steps} steps · ${age} old${viewers}${info.live ? "" : " · stored"}`);
    const thumb = row.querySelector("img") as HTMLImageElement;
    if (!hasPicture(info)) {
      thumb.classList.add("none");
    } else if (info.thumbnail_url && thumb.dataset["src"] !== info.thumbnail_url) {
      thumb.dataset["src"] = info.thumbnail_url;
      thumb.src = info.thumbnail_url;
    }
    const actions = rowActions(info.state, info.live);
    (row.querySelector('[data-testid="session-pause"]') as HTMLButtonElement).hidden = !actions.pause;
    (row.querySelector('[data-testid="session-stop"]') as HTMLButtonElement).hidden = !actions.stop;
  }

  private async act(id: string, action: "pause" | "stop"): Promise<void> {
    try {
      await this.api.control(id, action);
    } catch (error) {
      this.showError(messageOf(error));
    }
    await this.refresh();
  }

  private async remove(id: string): Promise<void> {
    try {
      await this.api.deleteSession(id);
      this.onDeleted(id);
    } catch (error) {
      this.showError(messageOf(error));
    }
    await this.refresh();
  }

  private async deleteFinished(): Promise<void> {
    try {
      const { deleted } = await this.api.deleteFinishedSessions();
      for (const id of deleted) this.onDeleted(id);
    } catch (error) {
      this.showError(messageOf(error));
    }
    await this.refresh();
  }
}

function paragraph(className: string, text: string): HTMLParagraphElement {
  const p = document.createElement("p");
  p.className = className;
  p.textContent = text;
  return p;
}

function messageOf(error: unknown): string {
  return error instanceof Error ? error.message : String(error);
}
