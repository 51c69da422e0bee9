/** The history behind the plots: the server's answer held, merged with live steps and polls,
 * thinned like the server's, looked up by step, and its values in words. */

import assert from "node:assert/strict";
import { describe, test } from "node:test";

import type { SessionHistory } from "../src/api";
import {
  appendHistory,
  emptyHistory,
  FIGURES,
  type History,
  historyOf,
  indexAtStep,
  lastStep,
  mergeHistory,
  PLOTS,
  type PlotSpec,
  PlotsPanel,
  formatTick,
  formatValue,
  plotData,
  plotTitle,
  rowOfStep,
  specFor,
  thin,
  yRange,
} from "../src/plots";
import { fakeContainer } from "./support/fake_dom";

function answer(steps: number[], extra: Partial<SessionHistory> = {}): SessionHistory {
  return {
    session: "s1",
    live: true,
    stride: 1,
    max_rows: 20_000,
    last_step: steps.length > 0 ? (steps[steps.length - 1] as number) : null,
    steps,
    robot_time_s: steps.map((s) => s * 0.5),
    position_error_m: steps.map((s) => s / 1000),
    effective_sample_size: steps.map(() => 10),
    coverage: steps.map((s) => Math.min(1, s / 100)),
    scans_per_s: steps.map((s) => (s === 0 ? null : 40)),
    known_area_m2: steps.map((s) => s / 10),
    pose: steps.map((s) => [s, -s, 0] as [number, number, number]),
    truth: steps.map((s) => [s, 0] as [number, number]),
    ...extra,
  };
}

function history(steps: number[]): History {
  return historyOf(answer(steps));
}

function range(from: number, to: number): number[] {
  return Array.from({ length: to - from }, (_, i) => from + i);
}

function spec(figure: string): PlotSpec {
  const found = PLOTS.find((p) => p.figure === figure) ?? PLOTS.find((p) => p.fallback?.figure === figure)?.fallback;
  assert.ok(found, figure);
  return found;
}

function aligned(h: History): void {
  for (const column of [h.pose, h.truth, ...FIGURES.map((f) => h[f])]) assert.equal(column.length, h.steps.length);
}

describe("historyOf", () => {
  test("copies the columns of the answer", () => {
    const source = answer([0, 1, 2]);
    const held = historyOf(source);
    source.steps.push(3);
    assert.deepEqual(held.steps, [0, 1, 2]);
    assert.deepEqual(held.scans_per_s, [null, 40, 40]);
    assert.deepEqual(held.pose[2], [2, -2, 0]);
    aligned(held);
  });
  test("refuses columns that do not line up", () => {
    assert.throws(() => historyOf(answer([0, 1], { coverage: [0.1] })), /line up/);
  });
});

describe("mergeHistory", () => {
  test("unites by step, the newer answer winning where both have a step", () => {
    const held = history([0, 2, 4]);
    const incoming = history([3, 4, 5]);
    incoming.effective_sample_size = [7, 8, 9];
    const merged = mergeHistory(held, incoming);
    assert.deepEqual(merged.steps, [0, 2, 3, 4, 5]);
    assert.deepEqual(merged.effective_sample_size, [10, 10, 7, 8, 9]);
    aligned(merged);
    assert.deepEqual(held.steps, [0, 2, 4], "the held history is not changed");
  });
  test("a live frame's steps fill in between polls", () => {
    const frames = mergeHistory(history([0, 13]), rowOfStep(27, { effective_sample_size: 4 }, [1, 2, 3], null));
    const polled = mergeHistory(frames, history(range(14, 30)));
    assert.deepEqual(polled.steps, [0, 13, ...range(14, 30)]);
    assert.equal(polled.effective_sample_size[polled.steps.indexOf(27)], 10, "the server's row wins");
  });
  test("keeps to the bound as the server does: every other row goes, the newest stays", () => {
    const merged = mergeHistory(history(range(0, 8)), history(range(8, 11)), 10);
    assert.equal(merged.stride, 2);
    assert.deepEqual(merged.steps, [0, 2, 4, 6, 8, 10]);
    const odd = mergeHistory(history(range(0, 10)), history([10, 11]), 10);
    assert.deepEqual(odd.steps, [0, 2, 4, 6, 8, 10, 11]);
    aligned(odd);
  });
  test("takes the larger stride", () => {
    const coarse = historyOf(answer([0, 4, 8], { stride: 4 }));
    assert.equal(mergeHistory(history([9]), coarse).stride, 4);
  });
});

describe("appendHistory", () => {
  test("pushes newer rows onto the held history, without copying it", () => {
    const held = history([0, 1]);
    const next = appendHistory(held, rowOfStep(2, { robot_time_s: 1, coverage: 0.5 }, [1, 1, 0], [1, 0.9]));
    assert.equal(next, held);
    assert.deepEqual(held.steps, [0, 1, 2]);
    assert.deepEqual(held.coverage, [0, 0.01, 0.5]);
    assert.deepEqual(held.truth[2], [1, 0.9]);
    aligned(held);
  });
  test("merges rows that are not all newer", () => {
    const held = history([0, 5]);
    const next = appendHistory(held, history([3, 6]));
    assert.notEqual(next, held);
    assert.deepEqual(next.steps, [0, 3, 5, 6]);
  });
  test("thins once over the bound", () => {
    let held = history(range(0, 10));
    held = appendHistory(held, rowOfStep(10, {}), 10);
    assert.deepEqual(held.steps, [0, 2, 4, 6, 8, 10]);
    assert.equal(held.stride, 2);
  });
});

describe("rowOfStep", () => {
  test("takes a frame's figures, null where unknown or not finite", () => {
    const row = rowOfStep(
      4,
      { robot_time_s: 2.5, position_error_m: null, effective_sample_size: 12, scans_per_s: Number.NaN },
      [0.1, 0.2, 0.3],
      [0.1, 0.25, 0],
    );
    assert.deepEqual(row.steps, [4]);
    assert.deepEqual(row.robot_time_s, [2.5]);
    assert.deepEqual(row.position_error_m, [null]);
    assert.deepEqual(row.scans_per_s, [null]);
    assert.deepEqual(row.coverage, [null]);
    assert.deepEqual(row.pose, [[0.1, 0.2, 0.3]]);
    assert.deepEqual(row.truth, [[0.1, 0.25]]);
    assert.deepEqual(rowOfStep(0, {}).pose, [null]);
  });
});

describe("thin", () => {
  test("halves until within the bound and leaves a small history alone", () => {
    const small = history([0, 1, 2]);
    assert.equal(thin(small, 10), small);
    const big = thin(history(range(0, 100)), 10);
    assert.ok(big.steps.length <= 10);
    assert.equal(big.steps[big.steps.length - 1], 99);
    for (const step of big.steps.slice(0, -1)) assert.equal(step % big.stride, 0);
    aligned(big);
  });
});

describe("indexAtStep", () => {
  test("the last row at or before the step", () => {
    const steps = [0, 2, 4, 8, 16];
    assert.equal(indexAtStep(steps, 0), 0);
    assert.equal(indexAtStep(steps, 3), 1);
    assert.equal(indexAtStep(steps, 8), 3);
    assert.equal(indexAtStep(steps, 100), 4);
    assert.equal(indexAtStep(steps, -5), 0);
    assert.equal(indexAtStep([], 3), -1);
    assert.equal(indexAtStep([7], 3), 0);
  });
  test("agrees with a linear search", () => {
    const steps = range(0, 200).map((i) => i * 3 + (i % 2));
    for (let step = -2; step < 620; step += 1) {
      let expected = 0;
      steps.forEach((s, i) => {
        if (s <= step) expected = i;
      });
      assert.equal(indexAtStep(steps, step), expected, String(step));
    }
  });
  test("lastStep", () => {
    assert.equal(lastStep(emptyHistory()), null);
    assert.equal(lastStep(history([1, 5])), 5);
  });
});

describe("what the charts show", () => {
  test("values scaled to the chart's unit, gaps where unknown", () => {
    const h = history([0, 1, 2]);
    h.position_error_m[1] = null;
    const [xs, ys] = plotData(h, spec("position_error_m"));
    assert.deepEqual(xs, [0, 1, 2]);
    assert.deepEqual(ys, [0, null, 0.2]);
    assert.deepEqual(plotData(h, spec("coverage"))[1], [0, 1, 2]);
  });
  test("off the simulator the coverage chart shows the known area", () => {
    const h = history([0, 1]);
    const coverage = PLOTS.find((p) => p.figure === "coverage") as PlotSpec;
    assert.equal(specFor(coverage, h).figure, "coverage");
    h.coverage = [null, null];
    assert.equal(specFor(coverage, h).figure, "known_area_m2");
    const error = PLOTS.find((p) => p.figure === "position_error_m") as PlotSpec;
    h.position_error_m = [null, null];
    assert.equal(specFor(error, h), error, "no fallback: the chart says it has nothing");
  });
  test("values in words", () => {
    assert.equal(formatValue(spec("position_error_m"), 0.0321), "3.2 cm");
    assert.equal(formatValue(spec("position_error_m"), 0.123), "12 cm");
    assert.equal(formatValue(spec("position_error_m"), 1.5), "150 cm");
    assert.equal(formatValue(spec("effective_sample_size"), 17.4), "17");
    assert.equal(formatValue(spec("effective_sample_size"), 3.25), "3.3");
    assert.equal(formatValue(spec("coverage"), 0.456), "46 %");
    assert.equal(formatValue(spec("coverage"), 1), "100 %");
    assert.equal(formatValue(spec("scans_per_s"), 38.2), "38/s");
    assert.equal(formatValue(spec("known_area_m2"), 1.234), "1.23 m²");
    assert.equal(formatValue(spec("scans_per_s"), null), "–");
    assert.equal(formatValue(spec("scans_per_s"), Number.NaN), "–");
  });
  test("captions name the unit", () => {
    assert.equal(plotTitle(spec("position_error_m")), "Position error (cm)");
    assert.equal(plotTitle(spec("coverage")), "Coverage (%)");
    assert.equal(plotTitle(spec("effective_sample_size")), "Effective sample size");
    assert.equal(plotTitle(spec("scans_per_s")), "Scans per second");
    assert.equal(plotTitle(spec("known_area_m2")), "Known area (m²)");
  });
  test("axis ticks are short", () => {
    assert.equal(formatTick(0), "0");
    assert.equal(formatTick(0.25), "0.25");
    assert.equal(formatTick(2.5), "2.5");
    assert.equal(formatTick(40), "40");
    assert.equal(formatTick(1500), "1.5k");
    assert.equal(formatTick(2000), "2k");
    assert.equal(formatTick(25_000), "25k");
  });
  test("the y axis starts at 0 and leaves room above the largest value", () => {
    assert.deepEqual(yRange(spec("coverage"), 40), [0, 100]);
    const [low, high] = yRange(spec("scans_per_s"), 50);
    assert.equal(low, 0);
    assert.ok(Math.abs(high - 55) < 1e-9);
    assert.deepEqual(yRange(spec("scans_per_s"), null), [0, 1]);
    assert.deepEqual(yRange(spec("position_error_m"), 0), [0, 1]);
  });
});

/** A history whose figures are all unknown: the panel loads and merges it but draws no chart
 * (uPlot needs a real canvas). */
function bare(steps: number[], lastStepOfAll?: number | null): SessionHistory {
  const nulls = steps.map(() => null);
  return answer(steps, {
    last_step: lastStepOfAll !== undefined ? lastStepOfAll : steps.length > 0 ? (steps[steps.length - 1] as number) : null,
    position_error_m: nulls,
    effective_sample_size: nulls,
    coverage: nulls,
    scans_per_s: nulls,
    known_area_m2: nulls,
  });
}

class FakeApi {
  readonly calls: [string, number | undefined][] = [];
  constructor(private readonly answers: (SessionHistory | Error)[]) {}
  getHistory(id: string, since?: number): Promise<SessionHistory> {
    this.calls.push([id, since]);
    const next = this.answers.length > 1 ? this.answers.shift() : this.answers[0];
    if (next === undefined) return Promise.reject(new Error("no answer"));
    return next instanceof Error ? Promise.reject(next) : Promise.resolve(next);
  }
}

const tick = (ms = 0): Promise<void> => new Promise((resolve) => setTimeout(resolve, ms));

async function until(condition: () => boolean): Promise<void> {
  for (let i = 0; i < 200 && !condition(); i += 1) await tick(2);
  assert.ok(condition(), "timed out");
}

describe("PlotsPanel", () => {
  test("loads a session's history in full and shows a chart per figure", async () => {
    const { element, html } = fakeContainer();
    const api = new FakeApi([bare([0, 1, 2])]);
    const panel = new PlotsPanel(html, api, { pollMs: 0 });
    const seen: number[][] = [];
    panel.onHistory = (h) => seen.push(h.steps.slice());
    assert.equal(element.hidden, true);
    assert.equal(element.dataset.testid, "plots");
    assert.equal(element.findClass("plot").length, 4);
    await panel.show("s1", false);
    assert.equal(element.hidden, false);
    assert.deepEqual(api.calls, [["s1", undefined]]);
    assert.deepEqual(panel.history.steps, [0, 1, 2]);
    assert.deepEqual(seen[seen.length - 1], [0, 1, 2]);
    await tick(5);
    const empty = element.findClass("plot-empty").map((e) => e.textContent);
    assert.ok(empty[0]?.includes("simulator"), String(empty[0]));
    await panel.show("s1", false);
    assert.equal(api.calls.length, 1, "the same session is not loaded again");
    panel.hide();
    assert.equal(element.hidden, true);
    assert.deepEqual(panel.history.steps, []);
  });

  test("a live session grows by its frames and by polls of the steps after the last answered", async () => {
    const { html } = fakeContainer();
    const api = new FakeApi([bare([0, 1]), bare([2, 3, 4]), bare([], 4)]);
    const panel = new PlotsPanel(html, api, { pollMs: 3 });
    await panel.show("s1", true);
    panel.onStep(6, { robot_time_s: 3 }, [1, 2, 0], null); // no figure: no chart (no canvas here)
    assert.deepEqual(panel.history.steps, [0, 1, 6]);
    await until(() => api.calls.length >= 3);
    assert.deepEqual(api.calls.slice(0, 3), [
      ["s1", undefined],
      ["s1", 1],
      ["s1", 4],
    ]);
    assert.deepEqual(panel.history.steps, [0, 1, 2, 3, 4, 6]);
    assert.deepEqual(panel.history.pose[5], [1, 2, 0]);
    panel.hide();
    const calls = api.calls.length;
    await tick(15);
    assert.equal(api.calls.length, calls, "no polls once hidden");
  });

  test("a reset (a step before the newest, or fewer steps on the server) starts over", async () => {
    const { html } = fakeContainer();
    const api = new FakeApi([bare([0, 1, 2, 3]), bare([0])]);
    const panel = new PlotsPanel(html, api, { pollMs: 0 });
    await panel.show("s1", true);
    panel.onStep(1, {});
    assert.deepEqual(panel.history.steps, [], "forgotten at once");
    await until(() => panel.history.steps.length > 0);
    assert.deepEqual(api.calls, [
      ["s1", undefined],
      ["s1", undefined],
    ]);
    assert.deepEqual(panel.history.steps, [0]);

    const reloaded = new FakeApi([bare([0, 1, 2]), bare([0, 1])]);
    const panel2 = new PlotsPanel(fakeContainer().html, reloaded, { pollMs: 0 });
    await panel2.show("s3", true);
    await panel2.reload(); // a new epoch in the frames
    assert.deepEqual(panel2.history.steps, [0, 1]);
    assert.equal(reloaded.calls.length, 2);

    const polled = new FakeApi([bare([0, 1, 2]), bare([], 0), bare([0])]);
    const again = new PlotsPanel(fakeContainer().html, polled, { pollMs: 3 });
    await again.show("s2", true);
    await until(() => polled.calls.length >= 3);
    assert.deepEqual(polled.calls.slice(0, 3), [
      ["s2", undefined],
      ["s2", 2],
      ["s2", undefined],
    ]);
    again.hide();
  });

  test("a session that has ended is loaded again (the final path's poses); errors are said", async () => {
    const { element, html } = fakeContainer();
    const api = new FakeApi([bare([0, 1]), new Error("Loading the session's history failed: not found")]);
    const panel = new PlotsPanel(html, api, { pollMs: 0 });
    await panel.show("s1", true);
    await panel.show("s1", false);
    assert.equal(api.calls.length, 2);
    const status = element.findClass("plots-status")[0];
    assert.equal(status?.textContent, "Loading the session's history failed: not found");
    assert.deepEqual(panel.history.steps, [0, 1], "what was loaded stays");
    panel.destroy();
  });

  test("the cursor marks a step; frames for no session are ignored", async () => {
    const { html } = fakeContainer();
    const panel = new PlotsPanel(html, new FakeApi([bare([0, 1])]), { pollMs: 0 });
    panel.onStep(3, {});
    assert.deepEqual(panel.history.steps, []);
    await panel.show("s1", false);
    panel.setCursor(1);
    panel.setCursor(null);
    panel.setCursor(Number.NaN);
    panel.hide();
  });
});
