import assert from "node:assert/strict";
import { describe, test } from "node:test";

import {
  checkHealth,
  describeHealth,
  HEALTH_URL,
  type HealthStatus,
  statusFromError,
  statusFromResponse,
} from "../src/health";

describe("statusFromResponse", () => {
  test("an ok answer gives the version", () => {
    const status = statusFromResponse(200, { status: "ok", version: "0.1.0" });
    assert.deepEqual(status, { kind: "ok", version: "0.1.0" });
  });

  test("an HTTP error names the status code", () => {
    assert.deepEqual(statusFromResponse(503, null), {
      kind: "error",
      message: "server error: HTTP 503",
    });
  });

  test("a status other than ok is reported", () => {
    const status = statusFromResponse(200, { status: "starting", version: "0.1.0" });
    assert.deepEqual(status, { kind: "error", message: 'server not ready: status "starting"' });
  });

  for (const body of [null, "ok", 42, [], {}, { status: "ok" }, { status: "ok", version: 1 }]) {
    test(`a malformed body is an error: ${JSON.stringify(body)}`, () => {
      assert.deepEqual(statusFromResponse(200, body), {
        kind: "error",
        message: "server error: unexpected answer from /api/health",
      });
    });
  }
});

describe("statusFromError", () => {
  test("a network failure says unreachable, with the browser's reason", () => {
    assert.deepEqual(statusFromError(new TypeError("Failed to fetch")), {
      kind: "error",
      message: "server unreachable: Failed to fetch",
    });
  });

  test("a timeout says how long it waited", () => {
    const timeout = new DOMException("signal timed out", "TimeoutError");
    assert.deepEqual(statusFromError(timeout), {
      kind: "error",
      message: "server unreachable: no answer within 5 s",
    });
  });

  test("a body that is not JSON is a server error", () => {
    assert.deepEqual(statusFromError(new SyntaxError("Unexpected token <")), {
      kind: "error",
      message: "server error: /api/health did not answer with JSON",
    });
  });

  test("anything else is still a clear message", () => {
    assert.deepEqual(statusFromError("boom"), { kind: "error", message: "server unreachable" });
  });
});

describe("describeHealth", () => {
  const cases: [HealthStatus, string][] = [
    [{ kind: "checking" }, "checking server…"],
    [{ kind: "ok", version: "1.2.3" }, "server ok (version 1.2.3)"],
    [{ kind: "error", message: "server error: HTTP 500" }, "server error: HTTP 500"],
  ];
  for (const [status, text] of cases) {
    test(`${status.kind} -> ${text}`, () => {
      assert.equal(describeHealth(status), text);
    });
  }
});

describe("checkHealth", () => {
  function fakeFetch(answer: () => Promise<Response>): { fetch: typeof fetch; urls: string[] } {
    const urls: string[] = [];
    const fetchFn = (input: RequestInfo | URL): Promise<Response> => {
      urls.push(String(input));
      return answer();
    };
    return { fetch: fetchFn as typeof fetch, urls };
  }

  test("asks the health route and reports ok", async () => {
    const fake = fakeFetch(async () => Response.json({ status: "ok", version: "0.1.0" }));
    assert.deepEqual(await checkHealth(fake.fetch), { kind: "ok", version: "0.1.0" });
    assert.deepEqual(fake.urls, [HEALTH_URL]);
  });

  test("reports an HTTP error without reading the body", async () => {
    const fake = fakeFetch(async () => new Response("<h1>Bad Gateway</h1>", { status: 502 }));
    assert.deepEqual(await checkHealth(fake.fetch), {
      kind: "error",
      message: "server error: HTTP 502",
    });
  });

  test("reports a page that is not JSON", async () => {
    const fake = fakeFetch(async () => new Response("<!doctype html>", { status: 200 }));
    assert.deepEqual(await checkHealth(fake.fetch), {
      kind: "error",
      message: "server error: /api/health did not answer with JSON",
    });
  });

  test("never throws when the network fails", async () => {
    const fake = fakeFetch(async () => {
      throw new TypeError("Failed to fetch");
    });
    assert.deepEqual(await checkHealth(fake.fetch), {
      kind: "error",
      message: "server unreachable: Failed to fetch",
    });
  });

  test("gives up after the timeout", async () => {
    const hanging = ((_input: RequestInfo | URL, init?: RequestInit) =>
      new Promise<Response>((_resolve, reject) => {
        init?.signal?.addEventListener("abort", () => reject(init.signal?.reason));
      })) as typeof fetch;
    // Node's AbortSignal.timeout timer does not keep the process alive; this one does.
    const keepAlive = setTimeout(() => undefined, 5_000);
    const status = await checkHealth(hanging, 250).finally(() => clearTimeout(keepAlive));
    assert.deepEqual(status, {
      kind: "error",
      message: "server unreachable: no answer within 0.25 s",
    });
  });
});
