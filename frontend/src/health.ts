/**
 * The server connection indicator: asks `GET /api/health` and says in words what it found.
 *
 * The pure parts (`statusFromResponse`, `statusFromError`, `describeHealth`) hold the logic
 * and are unit-tested; `checkHealth` does the fetch and `showHealth` writes to the page.
 */

export const HEALTH_URL = "/api/health";
export const HEALTH_TIMEOUT_MS = 5_000;

export type HealthStatus =
  | { readonly kind: "checking" }
  | { readonly kind: "ok"; readonly version: string }
  | { readonly kind: "error"; readonly message: string };

/** Interpret an HTTP answer of the health route: its status code and its parsed JSON body. */
export function statusFromResponse(httpStatus: number, body: unknown): HealthStatus {
  if (httpStatus < 200 || httpStatus > 299) {
    return { kind: "error", message: `server error: HTTP ${httpStatus}` };
  }
  if (typeof body === "object" && body !== null) {
    const { status, version } = body as Record<string, unknown>;
    if (status === "ok" && typeof version === "string" && version !== "") {
      return { kind: "ok", version };
    }
    if (typeof status === "string" && status !== "ok") {
      return { kind: "error", message: `server not ready: status "${status}"` };
    }
  }
  return { kind: "error", message: "server error: unexpected answer from /api/health" };
}

/** Interpret a failed request: no connection, a timeout, or a body that is not JSON. */
export function statusFromError(
  error: unknown,
  timeoutMs: number = HEALTH_TIMEOUT_MS,
): HealthStatus {
  if (error instanceof Error) {
    if (error.name === "TimeoutError" || error.name === "AbortError") {
      const seconds = timeoutMs / 1000;
      return { kind: "error", message: `server unreachable: no answer within ${seconds} s` };
    }
    if (error instanceof SyntaxError) {
      return { kind: "error", message: "server error: /api/health did not answer with JSON" };
    }
    if (error.message !== "") {
      return { kind: "error", message: `server unreachable: ${error.message}` };
    }
  }
  return { kind: "error", message: "server unreachable" };
}

/** The indicator's text. */
export function describeHealth(status: HealthStatus): string {
  switch (status.kind) {
    case "checking":
      return "checking server…";
    case "ok":
      return `server ok (version ${status.version})`;
    case "error":
      return status.message;
  }
}

/** Ask the server once; never throws. `fetchFn` is replaceable for tests. */
export async function checkHealth(
  fetchFn: typeof fetch = globalThis.fetch.bind(globalThis),
  timeoutMs: number = HEALTH_TIMEOUT_MS,
): Promise<HealthStatus> {
  try {
    const response = await fetchFn(HEALTH_URL, {
      headers: { Accept: "application/json" },
      cache: "no-store",
      signal: AbortSignal.timeout(timeoutMs),
    });
    const body: unknown = response.ok ? await response.json() : null;
    return statusFromResponse(response.status, body);
  } catch (error) {
    return statusFromError(error, timeoutMs);
  }
}

/** Show a status on the indicator element: its text, and `data-state` for the styling. */
export function showHealth(element: HTMLElement, status: HealthStatus): void {
  element.textContent = describeHealth(status);
  element.dataset["state"] = status.kind;
  element.title = status.kind === "ok" ? `GET ${HEALTH_URL} answered` : "";
}
