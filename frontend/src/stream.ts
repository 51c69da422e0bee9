/**
 * The WebSocket of one session: frames in (decoded), JSON messages out, and reconnection with
 * exponential backoff when the connection drops. The server starts every connection with a
 * snapshot, so reconnecting is also how the view resynchronises.
 */

import { decodeFrame, type Frame, FrameError } from "./protocol";

export type LinkState =
  | { kind: "idle" }
  | { kind: "connecting"; attempt: number }
  | { kind: "connected" }
  | { kind: "waiting"; attempt: number; delayMs: number }
  | { kind: "closed"; reason: string };

/** Close codes after which reconnecting cannot help (docs/protocol.md). */
const FINAL_CODES: Record<number, string> = {
  4404: "no such session",
  4409: "this session was restored from storage: downloads only, no live stream",
  4410: "the session was deleted",
};

/** Delay before reconnect attempt `attempt` (1, 2, …): 0.5 s doubling to at most 10 s. */
export function backoffMs(attempt: number, baseMs = 500, maxMs = 10_000): number {
  return Math.min(maxMs, baseMs * 2 ** Math.max(0, attempt - 1));
}

export function describeLink(state: LinkState): string {
  switch (state.kind) {
    case "idle":
      return "no session";
    case "connecting":
      return state.attempt > 1 ? `reconnecting (attempt ${state.attempt})…` : "connecting…";
    case "connected":
      return "live";
    case "waiting":
      return `connection lost — retrying in ${Math.ceil(state.delayMs / 1000)} s`;
    case "closed":
      return state.reason;
  }
}

/** A ping every this often keeps proxies from closing a quiet connection. */
export const PING_MS = 20_000;

export interface StreamHandlers {
  frame(frame: Frame): void;
  state(state: LinkState): void;
}

export class SessionStream {
  private socket: WebSocket | null = null;
  private attempt = 0;
  private timer: number | null = null;
  private pinger: number | null = null;
  private stopped = false;
  framesReceived = 0;
  bytesReceived = 0;
  state: LinkState = { kind: "idle" };

  constructor(
    private readonly url: string,
    private readonly handlers: StreamHandlers,
  ) {}

  open(): void {
    this.stopped = false;
    this.connect();
  }

  /** Close for good (another session, or none). */
  close(): void {
    this.stopped = true;
    if (this.timer !== null) window.clearTimeout(this.timer);
    this.timer = null;
    if (this.pinger !== null) window.clearInterval(this.pinger);
    this.pinger = null;
    const socket = this.socket;
    this.socket = null;
    socket?.close(1000, "the dashboard closed the view");
    this.setState({ kind: "idle" });
  }

  /** Drop the current connection as if the network had failed (the e2e tests use it). */
  drop(): void {
    this.socket?.close(4000, "dropped by the dashboard");
  }

  get connected(): boolean {
    return this.socket !== null && this.socket.readyState === WebSocket.OPEN;
  }

  /** Send a JSON message; false when there is no open connection. */
  send(message: object): boolean {
    if (!this.connected || this.socket === null) return false;
    this.socket.send(JSON.stringify(message));
    return true;
  }

  private setState(state: LinkState): void {
    this.state = state;
    this.handlers.state(state);
  }

  private connect(): void {
    this.attempt += 1;
    this.setState({ kind: "connecting", attempt: this.attempt });
    const absolute = new URL(this.url, window.location.href);
    absolute.protocol = absolute.protocol === "https:" ? "wss:" : "ws:";
    const socket = new WebSocket(absolute.href);
    socket.binaryType = "arraybuffer";
    this.socket = socket;
    socket.onopen = () => {
      if (this.socket !== socket) return;
      this.attempt = 0;
      this.setState({ kind: "connected" });
      if (this.pinger !== null) window.clearInterval(this.pinger);
      this.pinger = window.setInterval(() => this.send({ type: "ping" }), PING_MS);
    };
    socket.onmessage = (event: MessageEvent) => {
      if (this.socket !== socket || !(event.data instanceof ArrayBuffer)) return;
      this.framesReceived += 1;
      this.bytesReceived += event.data.byteLength;
      let frame: Frame;
      try {
        frame = decodeFrame(event.data);
      } catch (error) {
        const message = error instanceof FrameError ? error.message : String(error);
        console.warn(`ignored a frame the dashboard cannot read: ${message}`);
        return;
      }
      this.handlers.frame(frame);
    };
    socket.onclose = (event: CloseEvent) => {
      if (this.socket !== socket) return;
      this.socket = null;
      if (this.pinger !== null) window.clearInterval(this.pinger);
      this.pinger = null;
      if (this.stopped) return;
      const final = FINAL_CODES[event.code];
      if (final !== undefined) {
        this.setState({ kind: "closed", reason: final });
        return;
      }
      const delayMs = backoffMs(this.attempt + 1);
      this.setState({ kind: "waiting", attempt: this.attempt + 1, delayMs });
      this.timer = window.setTimeout(() => {
        this.timer = null;
        if (!this.stopped) this.connect();
      }, delayMs);
    };
  }
}
