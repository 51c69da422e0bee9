/**
 * A stand-in for CanvasRenderingContext2D that records what is drawn: every method call with
 * its arguments and every property set, in order. The layer tests read the record.
 */

export interface Call {
  name: string;
  args: unknown[];
}

export interface Recording {
  ctx: CanvasRenderingContext2D;
  calls: Call[];
  /** The calls of one method. */
  named(name: string): Call[];
  /** The value a property had when `method` was called the `nth` time (0-based). */
  styleAt(property: string, method: string, nth?: number): unknown;
}

export function recordingContext(): Recording {
  const calls: Call[] = [];
  const state: Record<string, unknown> = {};
  const snapshots: { name: string; state: Record<string, unknown> }[] = [];
  const ctx = new Proxy(state, {
    get(target, key) {
      if (typeof key !== "string") return undefined;
      if (key in target) return target[key];
      return (...args: unknown[]) => {
        calls.push({ name: key, args });
        snapshots.push({ name: key, state: { ...target } });
        if (key === "measureText") return { width: 7 * String(args[0]).length };
        return undefined;
      };
    },
    set(target, key, value) {
      if (typeof key === "string") {
        target[key] = value;
        calls.push({ name: `set:${key}`, args: [value] });
      }
      return true;
    },
  }) as unknown as CanvasRenderingContext2D;
  return {
    ctx,
    calls,
    named: (name) => calls.filter((call) => call.name === name),
    styleAt: (property, method, nth = 0) => snapshots.filter((s) => s.name === method)[nth]?.state[property],
  };
}
