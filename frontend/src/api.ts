/**
 * The REST client: typed answers of the service's /api routes (docs/protocol.md), and every
 * failure turned into an ApiError whose message says in words what went wrong.
 */

import type { Stats } from "./protocol";
import type { SessionState } from "./session_state";

export interface World {
  id: string;
  name: string;
  source: "bundled" | "uploaded" | string;
  resolution_m: number;
  origin: [number, number];
  width_px: number;
  height_px: number;
  start: [number, number, number];
  image_url: string;
  created: number | null;
  /** How the walls were read from the image (an upload's: the uploaded one), ROS map_server's fields. */
  negate: boolean;
  occupied_thresh: number;
  free_thresh: number;
  mode: "trinary" | "scale" | string;
}

/** explore: frontier exploration, done when no reachable frontier is left (the default). */
export type Policy = "explore" | "wall-follow" | "teleop";
/** What drives a session: the simulator, a replayed log, or a real EV3. */
export type SessionSource = "sim" | "log" | "ev3";

export interface SessionRequest {
  world_id: string;
  particles: number;
  policy: Policy;
  max_steps: number;
  speed: number;
  rectilinear_walls?: boolean;
  seed?: number;
  autostart?: boolean;
}

export interface SessionInfo {
  id: string;
  world_id: string | null;
  log_id: string | null;
  state: SessionState;
  /** Why a finished session finished (explored, step limit, stopped, end of log); else null. */
  finish_reason: string | null;
  steps: number;
  settings: {
    particles?: number;
    policy?: Policy;
    speed?: number;
    max_steps?: number;
    rectilinear_walls?: boolean;
    source?: SessionSource;
    ev3_host?: string | null;
    ev3_port?: number | null;
  } & Record<string, unknown>;
  stats: Stats;
  error: string | null;
  live: boolean;
  snapshot_at: number | null;
  /** A snapshot is still writing its files (after a pause, step or stop); downloads wait for it. */
  saving_map: boolean;
  websocket_url: string;
  downloads: Record<string, string>;
  /** What the session runs on (older servers: read settings.source). */
  source?: SessionSource;
  /** WebSocket viewers attached now. */
  viewers?: number;
  /** One line beside the state: why it finished, failed, was disconnected or paused. */
  reason?: string | null;
  /** A small PNG of the map (404 while a replay or an EV3 has none yet). */
  thumbnail_url?: string;
  /** Unix times of its creation and of its last change. */
  created?: number;
  updated?: number;
}

/** A session that replays a log uploaded with `uploadLog` (or another session's recording). */
export interface LogSessionRequest {
  source: "log";
  log_id: string;
  particles: number;
  max_steps: number;
  speed: number;
  /** Left out: the server picks by the log's sensor (on for the EV3's, off for laser scanners). */
  rectilinear_walls?: boolean;
}

export type ControlAction = "start" | "pause" | "step" | "stop" | "reset";

/** A session that drives a real EV3 running ev3_agent (docs/ev3_protocol.md). */
export interface Ev3SessionRequest {
  source: "ev3";
  host: string;
  port: number;
  token: string;
  policy: Policy;
  particles: number;
  max_steps: number;
  rectilinear_walls: boolean;
  /** A session whose link dropped runs on by itself when it is back (the server's default). */
  auto_resume?: boolean;
}

/** GET /api/sessions/{id}/robot: what the brick reports (EV3 sessions only). */
export interface RobotStatus {
  connected: boolean;
  host: string;
  port: number;
  battery_v: number | null;
  devices: Record<string, unknown>;
  hardware: string | null;
  last_error: string | null;
  last_stop_reason: string | null;
  reconnect_count: number;
  bump_count: number;
}

/**
 * GET /api/sessions/{id}/history: the session's figures step by step, every column as long as
 * `steps` (null where unknown: position error and coverage off the simulator, scans per second
 * of a run rebuilt after a restart). Rows are every `stride`-th step plus the newest.
 */
export interface SessionHistory {
  session: string;
  /** The session is live: its history may still grow (poll with `since`). */
  live: boolean;
  stride: number;
  max_rows: number;
  /** The newest step of the whole history, whatever `since` left out; null before the first. */
  last_step: number | null;
  steps: number[];
  robot_time_s: (number | null)[];
  position_error_m: (number | null)[];
  effective_sample_size: (number | null)[];
  /** 0…1 of the reachable floor. */
  coverage: (number | null)[];
  scans_per_s: (number | null)[];
  known_area_m2: (number | null)[];
  /** The best path's [x, y, theta] at each step (map frame), as the path stands now. */
  pose: ([number, number, number] | null)[];
  /** The true [x, y] (map frame) where the observations carry it. */
  truth: ([number, number] | null)[];
}

/** A request that failed: `status` is the HTTP status (0: no answer at all). */
export class ApiError extends Error {
  override name = "ApiError";
  constructor(
    message: string,
    readonly status: number,
  ) {
    super(message);
  }
}

/** The words for an HTTP failure: the server's `detail` when it gave one. */
export function describeFailure(status: number, body: unknown, what: string): string {
  if (typeof body === "object" && body !== null) {
    const detail = (body as { detail?: unknown }).detail;
    if (typeof detail === "string" && detail !== "") return detail;
    if (Array.isArray(detail)) {
      return detail
        .map((item: unknown) =>
          typeof item === "object" && item !== null && "msg" in item ? String((item as { msg: unknown }).msg) : String(item),
        )
        .join("; ");
    }
  }
  const reasons: Record<number, string> = {
    401: "not signed in; open the link the server printed",
    403: "refused by the server",
    404: "not found",
    409: "not possible in the session's current state",
    413: "the file is too large",
    415: "the file is not an image the server reads (PNG, PGM or JPG)",
    422: "the server could not use what was sent",
    429: "too many sessions are running; pause or stop one first",
    500: "the server failed; see its log",
    502: "the server is not reachable (bad gateway)",
    503: "the server is not ready",
  };
  return `${what} failed: ${reasons[status] ?? `HTTP ${status}`}`;
}

export class Api {
  /** Called when the server answers 401: the page has no valid sign-in cookie. */
  onUnauthorized: (() => void) | null = null;

  constructor(private readonly fetchFn: typeof fetch = globalThis.fetch.bind(globalThis)) {}

  private async request<T>(what: string, path: string, init?: RequestInit): Promise<T> {
    let response: Response;
    try {
      response = await this.fetchFn(path, { ...init, headers: { Accept: "application/json", ...init?.headers } });
    } catch (error) {
      const reason = error instanceof Error && error.message !== "" ? ` (${error.message})` : "";
      throw new ApiError(`${what} failed: the server did not answer${reason}`, 0);
    }
    let body: unknown = null;
    if (response.status !== 204) {
      try {
        body = await response.json();
      } catch {
        body = null;
      }
    }
    if (!response.ok) {
      if (response.status === 401) this.onUnauthorized?.();
      throw new ApiError(describeFailure(response.status, body, what), response.status);
    }
    return body as T;
  }

  listWorlds(): Promise<World[]> {
    return this.request("Loading the worlds", "/api/worlds");
  }

  getWorld(id: string): Promise<World> {
    return this.request("Loading the world", `/api/worlds/${encodeURIComponent(id)}`);
  }

  /**
   * Upload an image, with an optional map_server YAML and form fields (which win over the YAML's);
   * answers the new world's id.
   */
  uploadWorld(upload: {
    image: Blob;
    filename: string;
    yaml?: { file: Blob; filename: string } | null;
    resolution?: number;
    origin?: [number, number];
    negate?: boolean;
    occupiedThresh?: number;
    freeThresh?: number;
    start?: [number, number, number] | null;
    name?: string;
  }): Promise<{ id: string }> {
    const form = new FormData();
    form.append("image", upload.image, upload.filename);
    if (upload.yaml) form.append("yaml", upload.yaml.file, upload.yaml.filename);
    if (upload.resolution !== undefined) form.append("resolution", String(upload.resolution));
    if (upload.origin) {
      form.append("origin_x", String(upload.origin[0]));
      form.append("origin_y", String(upload.origin[1]));
    }
    if (upload.negate !== undefined) form.append("negate", upload.negate ? "1" : "0");
    if (upload.occupiedThresh !== undefined) form.append("occupied_thresh", String(upload.occupiedThresh));
    if (upload.freeThresh !== undefined) form.append("free_thresh", String(upload.freeThresh));
    if (upload.name !== undefined && upload.name !== "") form.append("name", upload.name);
    if (upload.start) {
      form.append("start_x", String(upload.start[0]));
      form.append("start_y", String(upload.start[1]));
      form.append("start_theta", String(upload.start[2]));
    }
    return this.request("Uploading the world", "/api/worlds", { method: "POST", body: form });
  }

  /** Upload a log to replay (our .jsonl, CARMEN .log/.clf, gzip or not, BreezySLAM .dat). */
  uploadLog(log: Blob, filename: string): Promise<{ id: string }> {
    const form = new FormData();
    form.append("log", log, filename);
    return this.request("Uploading the log", "/api/logs", { method: "POST", body: form });
  }

  createSession(body: SessionRequest | Ev3SessionRequest | LogSessionRequest): Promise<{ id: string }> {
    return this.request("Creating the session", "/api/sessions", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
  }

  getSession(id: string): Promise<SessionInfo> {
    return this.request("Loading the session", `/api/sessions/${encodeURIComponent(id)}`);
  }

  /** Every session the server holds, oldest first (also those restored after a restart). */
  listSessions(): Promise<SessionInfo[]> {
    return this.request("Loading the sessions", "/api/sessions");
  }

  /** Delete a session with its files (a running one is stopped first). */
  deleteSession(id: string): Promise<void> {
    return this.request("Deleting the session", `/api/sessions/${encodeURIComponent(id)}`, { method: "DELETE" });
  }

  /** Delete every finished session; answers the ids deleted. */
  deleteFinishedSessions(): Promise<{ deleted: string[] }> {
    return this.request("Deleting the finished sessions", "/api/sessions?state=finished", { method: "DELETE" });
  }

  /** The session's figures step by step; `since`: only the steps after that one. */
  getHistory(id: string, since?: number): Promise<SessionHistory> {
    const query = since === undefined ? "" : `?since=${Math.floor(since)}`;
    return this.request("Loading the session's history", `/api/sessions/${encodeURIComponent(id)}/history${query}`);
  }

  robotStatus(id: string): Promise<RobotStatus> {
    return this.request("Asking the EV3", `/api/sessions/${encodeURIComponent(id)}/robot`);
  }

  control(id: string, action: ControlAction): Promise<SessionInfo> {
    return this.post(id, { action }, `${action[0]?.toUpperCase()}${action.slice(1)}`);
  }

  setSpeed(id: string, speed: number): Promise<SessionInfo> {
    return this.post(id, { action: "speed", speed }, "Changing the speed");
  }

  teleop(id: string, command: string): Promise<SessionInfo> {
    return this.post(id, { action: "teleop", command }, "Driving");
  }

  /** Drive to a point of the map frame (m) along a planned path; starts a session that waits. */
  goTo(id: string, x: number, y: number): Promise<SessionInfo> {
    return this.post(id, { action: "go_to", x, y }, "Going there");
  }

  cancelGoal(id: string): Promise<SessionInfo> {
    return this.post(id, { action: "cancel_goal" }, "Cancelling the goal");
  }

  private post(id: string, body: object, what: string): Promise<SessionInfo> {
    return this.request(what, `/api/sessions/${encodeURIComponent(id)}/control`, {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
  }
}

/** Where a session's file downloads from. */
export function downloadUrl(sessionId: string, file: string): string {
  return `/api/sessions/${encodeURIComponent(sessionId)}/${file}`;
}
