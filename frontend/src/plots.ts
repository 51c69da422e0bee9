/**
 * Plots of a session's figures over its steps: position error against the truth (simulator),
 * effective sample size, coverage (off the simulator: the known area) and scans per second,
 * one small uPlot chart each, stacked when narrow. The history comes from
 * GET /api/sessions/{id}/history (docs/protocol.md): in full when a session is shown, then, while
 * it runs, the frames' steps as they come (`onStep`) and a poll of `?since=` for the steps the
 * frames skipped. A cursor (`setCursor`, driven by the time slider) marks one step on every chart.
 *
 * The pure part (the history held, merged and thinned like the server's, step lookup, formatting)
 * is exported for the unit tests.
 */

import uPlot from "uplot";

import type { SessionHistory } from "./api";
import type { Pose3 } from "./model";
import type { Stats } from "./protocol";

/** The server's bound (backend/service/stats_history.py), which the dashboard keeps too. */
export const MAX_ROWS = 20_000;
export const FIGURES = [
  "robot_time_s",
  "position_error_m",
  "effective_sample_size",
  "coverage",
  "scans_per_s",
  "known_area_m2",
] as const;
export type Figure = (typeof FIGURES)[number];
export type Column = (number | null)[];

/** What the dashboard holds of a session's history: columns aligned with `steps`, ascending. */
export type History = {
  /** Rows are kept for every stride-th step (and the newest): 1 until there are MAX_ROWS. */
  stride: number;
  steps: number[];
  pose: (Pose3 | null)[];
  truth: ([number, number] | null)[];
} & Record<Figure, Column>;

const DASH = "–";

export function emptyHistory(): History {
  const history = { stride: 1, steps: [], pose: [], truth: [] } as unknown as History;
  for (const figure of FIGURES) history[figure] = [];
  return history;
}

/** The server's answer as the history held (the columns copied, so the answer can go). */
export function historyOf(answer: SessionHistory): History {
  const history = emptyHistory();
  history.stride = Math.max(1, answer.stride || 1);
  history.steps = answer.steps.slice();
  history.pose = answer.pose.slice();
  history.truth = answer.truth.slice();
  for (const figure of FIGURES) history[figure] = (answer[figure] ?? []).slice();
  const rows = history.steps.length;
  for (const column of [history.pose, history.truth, ...FIGURES.map((f) => history[f])]) {
    if (column.length !== rows) throw new Error("the history's columns do not line up");
  }
  return history;
}

function finiteOrNull(value: number | null | undefined): number | null {
  return typeof value === "number" && Number.isFinite(value) ? value : null;
}

/** One row from a frame: its step, its stats, and the best and true poses it carries. */
export function rowOfStep(
  step: number,
  stats: Stats,
  pose: readonly number[] | null = null,
  truth: readonly number[] | null = null,
): History {
  const row = emptyHistory();
  row.steps = [step];
  for (const figure of FIGURES) row[figure] = [finiteOrNull(stats[figure])];
  row.pose = [pose !== null && pose.length >= 3 ? [pose[0] as number, pose[1] as number, pose[2] as number] : null];
  row.truth = [truth !== null && truth.length >= 2 ? [truth[0] as number, truth[1] as number] : null];
  return row;
}

function pick(history: History, rows: readonly number[]): History {
  const out = emptyHistory();
  out.stride = history.stride;
  out.steps = rows.map((i) => history.steps[i] as number);
  out.pose = rows.map((i) => history.pose[i] ?? null);
  out.truth = rows.map((i) => history.truth[i] ?? null);
  for (const figure of FIGURES) out[figure] = rows.map((i) => history[figure][i] ?? null);
  return out;
}

/**
 * The server's bound, applied to what the dashboard holds: while there are more than `maxRows`
 * rows, the stride doubles and only the steps on it stay, with the newest.
 */
export function thin(history: History, maxRows: number = MAX_ROWS): History {
  let current = history;
  while (current.steps.length > Math.max(2, maxRows)) {
    const stride = current.stride * 2;
    const last = current.steps.length - 1;
    const kept: number[] = [];
    current.steps.forEach((step, i) => {
      if (i === last || step % stride === 0) kept.push(i);
    });
    current = pick(current, kept);
    current.stride = stride;
  }
  return current;
}

/**
 * Both histories' rows by step, ascending; where both have a step, `incoming`'s. A stride is
 * the larger of the two; the result is thinned to `maxRows`.
 */
export function mergeHistory(held: History, incoming: History, maxRows: number = MAX_ROWS): History {
  const out = emptyHistory();
  out.stride = Math.max(held.stride, incoming.stride);
  const take = (from: History, i: number): void => {
    out.steps.push(from.steps[i] as number);
    out.pose.push(from.pose[i] ?? null);
    out.truth.push(from.truth[i] ?? null);
    for (const figure of FIGURES) out[figure].push(from[figure][i] ?? null);
  };
  let a = 0;
  let b = 0;
  while (a < held.steps.length || b < incoming.steps.length) {
    const stepA = a < held.steps.length ? (held.steps[a] as number) : Infinity;
    const stepB = b < incoming.steps.length ? (incoming.steps[b] as number) : Infinity;
    if (stepB <= stepA) {
      take(incoming, b);
      b += 1;
      if (stepA === stepB) a += 1;
    } else {
      take(held, a);
      a += 1;
    }
  }
  return thin(out, maxRows);
}

/**
 * `mergeHistory`, but rows that all come after the newest held are pushed onto `held` itself
 * (a live step: no copy of the whole history each frame); returns the history to hold.
 */
export function appendHistory(held: History, incoming: History, maxRows: number = MAX_ROWS): History {
  const newest = lastStep(held);
  const first = incoming.steps[0];
  if (first === undefined) return held;
  if (newest !== null && first <= newest) return mergeHistory(held, incoming, maxRows);
  held.stride = Math.max(held.stride, incoming.stride);
  for (let i = 0; i < incoming.steps.length; i += 1) {
    held.steps.push(incoming.steps[i] as number);
    held.pose.push(incoming.pose[i] ?? null);
    held.truth.push(incoming.truth[i] ?? null);
    for (const figure of FIGURES) held[figure].push(incoming[figure][i] ?? null);
  }
  return thin(held, maxRows);
}

/** The newest step held, or null. */
export function lastStep(history: History): number | null {
  const n = history.steps.length;
  return n > 0 ? (history.steps[n - 1] as number) : null;
}

/**
 * The row shown at `step`: the last one at or before it (the first row for an earlier step),
 * -1 when there are none. Binary search: steps ascend.
 */
export function indexAtStep(steps: readonly number[], step: number): number {
  if (steps.length === 0) return -1;
  let low = 0;
  let high = steps.length - 1;
  if (step <= (steps[0] as number)) return 0;
  while (low < high) {
    const mid = (low + high + 1) >> 1;
    if ((steps[mid] as number) <= step) low = mid;
    else high = mid - 1;
  }
  return low;
}

/** What each chart shows: the figure, its title, and how its values read. */
export interface PlotSpec {
  figure: Figure;
  title: string;
  unit: string;
  /** From the history's value to the plotted one (metres to centimetres, 0…1 to percent). */
  scale: number;
  /** Decimals of a value under 10 (one fewer up to 100, none beyond). */
  decimals: number;
  colour: string;
  /** Shown when the column has no value: a figure the source does not have. */
  missing: string;
  /** A fixed top of the y axis (coverage: 100 %); otherwise the data's. */
  max?: number;
  /** The figure shown instead when this one has no value (off the simulator). */
  fallback?: PlotSpec;
}

export const PLOTS: readonly PlotSpec[] = [
  {
    figure: "position_error_m",
    decimals: 1,
    title: "Position error",
    unit: "cm",
    scale: 100,
    colour: "#c8102e",
    missing: "only in the simulator, which knows the true pose",
  },
  {
    figure: "effective_sample_size",
    decimals: 1,
    title: "Effective sample size",
    unit: "",
    scale: 1,
    colour: "#1d4ed8",
    missing: "no steps yet",
  },
  {
    figure: "coverage",
    decimals: 1,
    title: "Coverage",
    unit: "%",
    scale: 100,
    colour: "#15803d",
    missing: "only in the simulator",
    max: 100,
    fallback: {
      figure: "known_area_m2",
      decimals: 2,
      title: "Known area",
      unit: "m²",
      scale: 1,
      colour: "#15803d",
      missing: "no steps yet",
    },
  },
  {
    figure: "scans_per_s",
    decimals: 1,
    title: "Scans per second",
    unit: "/s",
    scale: 1,
    colour: "#b7791f",
    missing: "not measured (a run rebuilt after a restart)",
  },
];

/** Whether a column has any value to plot. */
export function hasValues(column: Column): boolean {
  return column.some((value) => value !== null && Number.isFinite(value));
}

/** The spec a chart shows for this history: its own, or its fallback when it has no values. */
export function specFor(spec: PlotSpec, history: History): PlotSpec {
  if (spec.fallback !== undefined && !hasValues(history[spec.figure]) && hasValues(history[spec.fallback.figure])) {
    return spec.fallback;
  }
  return spec;
}

/** A value as the chart's caption and axis read it: "3.2 cm", "17", "45 %", "1.23 m²". */
export function formatValue(spec: PlotSpec, value: number | null | undefined): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return DASH;
  const shown = value * spec.scale;
  const magnitude = Math.abs(shown);
  const digits = magnitude >= 99.5 ? 0 : magnitude >= 9.95 ? Math.max(0, spec.decimals - 1) : spec.decimals;
  const text = shown.toFixed(digits);
  if (spec.unit === "") return text;
  return spec.unit.startsWith("/") ? `${text}${spec.unit}` : `${text} ${spec.unit}`;
}

/** The chart's caption: "Position error (cm)"; a rate's unit is in its name already. */
export function plotTitle(spec: PlotSpec): string {
  return spec.unit === "" || spec.unit.startsWith("/") ? spec.title : `${spec.title} (${spec.unit})`;
}

/** An axis tick: short (no unit, which the caption says), at most 3 significant digits. */
export function formatTick(value: number): string {
  if (!Number.isFinite(value)) return "";
  const magnitude = Math.abs(value);
  if (magnitude >= 10_000) return `${Math.round(value / 1000)}k`;
  if (magnitude >= 1000) return `${(value / 1000).toFixed(1).replace(/\.0$/, "")}k`;
  if (magnitude >= 10 || value === 0) return String(Math.round(value));
  return String(Number(value.toPrecision(2)));
}

/** uPlot's data for one chart: x = steps, y = the figure scaled (null: a gap in the line). */
export function plotData(history: History, spec: PlotSpec): [number[], (number | null)[]] {
  const column = history[spec.figure];
  return [
    history.steps,
    column.map((value) => (value === null || !Number.isFinite(value) ? null : value * spec.scale)),
  ];
}

/** The y range of a chart: from 0 to a bit above the largest value (or the fixed top). */
export function yRange(spec: PlotSpec, max: number | null): [number, number] {
  if (spec.max !== undefined) return [0, spec.max];
  const top = max !== null && Number.isFinite(max) && max > 0 ? max * 1.1 : 1;
  return [0, top];
}

// ---------------------------------------------------------------------------- the panel (DOM)

/** Where the panel gets a history (the Api, or a fake in tests). */
export interface HistorySource {
  getHistory(id: string, since?: number): Promise<SessionHistory>;
}

export interface PlotsOptions {
  /** How often a live session's new steps are asked for (ms); 0: never (frames only). */
  pollMs?: number;
  /** Height of each chart's plotting area, CSS pixels. */
  chartHeight?: number;
  maxRows?: number;
}

interface Chart {
  spec: PlotSpec;
  shown: PlotSpec;
  figure: HTMLElement;
  title: HTMLElement;
  value: HTMLElement;
  canvas: HTMLElement;
  empty: HTMLElement;
  plot: uPlot | null;
  hoverIndex: number | null;
}

export class PlotsPanel {
  /** Whenever the history held changes (a load, a poll, a live step): the time slider loads it. */
  onHistory: ((history: History) => void) | null = null;
  /** The user clicked a chart at `step` (e.g. to move the time slider there). */
  onSeek: ((step: number) => void) | null = null;

  private data: History = emptyHistory();
  private message = "";
  private session: string | null = null;
  private isLive = false;
  private cursorStep: number | null = null;
  /** The newest step the server has answered for: the next poll asks for those after it. */
  private polledTo: number | null = null;
  private generation = 0;
  private pollTimer: ReturnType<typeof setInterval> | null = null;
  /** A load or a poll is under way (polls wait for it). */
  private busy = false;
  private drawQueued = false;
  private readonly charts: Chart[];
  private readonly status: HTMLElement;
  private readonly resizer: ResizeObserver | null;
  private readonly pollMs: number;
  private readonly chartHeight: number;
  private readonly maxRows: number;

  constructor(
    readonly container: HTMLElement,
    private readonly api: HistorySource,
    options: PlotsOptions = {},
  ) {
    this.pollMs = options.pollMs ?? 1000;
    this.chartHeight = options.chartHeight ?? 110;
    this.maxRows = options.maxRows ?? MAX_ROWS;
    const doc = container.ownerDocument;
    container.classList.add("plots");
    if (container.dataset.testid === undefined) container.dataset.testid = "plots";
    this.status = doc.createElement("p");
    this.status.className = "plots-status";
    this.status.setAttribute("role", "status");
    container.append(this.status);
    this.charts = PLOTS.map((spec) => {
      const figure = doc.createElement("figure");
      figure.className = "plot";
      figure.dataset.figure = spec.figure;
      const caption = doc.createElement("figcaption");
      const title = doc.createElement("span");
      title.className = "plot-title";
      const value = doc.createElement("span");
      value.className = "plot-value";
      caption.append(title, value);
      const canvas = doc.createElement("div");
      canvas.className = "plot-canvas";
      canvas.style.minHeight = `${this.chartHeight}px`;
      const empty = doc.createElement("p");
      empty.className = "plot-empty";
      figure.append(caption, canvas, empty);
      container.append(figure);
      return { spec, shown: spec, figure, title, value, canvas, empty, plot: null, hoverIndex: null };
    });
    this.resizer = typeof ResizeObserver === "function" ? new ResizeObserver(() => this.resize()) : null;
    this.resizer?.observe(container);
    container.hidden = true;
    this.render();
  }

  /** The history held for the session shown. */
  get history(): History {
    return this.data;
  }

  get sessionId(): string | null {
    return this.session;
  }

  get live(): boolean {
    return this.isLive;
  }

  /**
   * Show a session's history: loaded in full for another session (or when a live one has
   * ended, so that the poses are the final path's); `live` keeps it growing (polls, `onStep`).
   */
  async show(sessionId: string, live: boolean): Promise<void> {
    const same = sessionId === this.session;
    const ended = same && this.isLive && !live;
    this.session = sessionId;
    this.isLive = live;
    this.container.hidden = false;
    this.schedulePolling();
    if (!same || ended || this.data.steps.length === 0) {
      if (!same) {
        this.cursorStep = null;
        this.replace(emptyHistory(), "Loading the history…");
      }
      await this.load();
    }
    this.resize();
  }

  /** Forget what is held and load it again: call it when the frames start a new epoch (the
   * session was reset), which a step lower than the newest held also tells. */
  async reload(): Promise<void> {
    if (this.session === null) return;
    this.polledTo = null;
    this.replace(emptyHistory(), "");
    await this.load();
  }

  /** Hide the panel and forget the session (no polls). */
  hide(): void {
    this.generation += 1;
    this.busy = false;
    this.session = null;
    this.isLive = false;
    this.schedulePolling();
    this.cursorStep = null;
    this.container.hidden = true;
    this.replace(emptyHistory(), "");
  }

  /**
   * A live frame's step and stats (and best and true poses), appended at once; a step before the
   * newest held means the session was reset: the history starts over.
   */
  onStep(step: number, stats: Stats, pose: readonly number[] | null = null, truth: readonly number[] | null = null): void {
    if (this.session === null || !Number.isFinite(step) || step < 0) return;
    const newest = lastStep(this.data);
    if (newest !== null && step < newest) {
      this.restart();
      return;
    }
    this.data = appendHistory(this.data, rowOfStep(step, stats, pose, truth), this.maxRows);
    this.changed();
  }

  /** Mark `step` on every chart (null: no mark). */
  setCursor(step: number | null): void {
    const next = step !== null && Number.isFinite(step) ? step : null;
    if (next === this.cursorStep) return;
    this.cursorStep = next;
    for (const chart of this.charts) chart.plot?.redraw(false, false);
    this.captions();
  }

  /** Fit the charts to their boxes (also called by a ResizeObserver). */
  resize(): void {
    for (const chart of this.charts) {
      const width = Math.floor(chart.canvas.clientWidth);
      if (chart.plot !== null && width > 0 && width !== chart.plot.width) {
        chart.plot.setSize({ width, height: this.chartHeight });
      }
    }
  }

  destroy(): void {
    this.hide();
    this.resizer?.disconnect();
    for (const chart of this.charts) {
      chart.plot?.destroy();
      chart.plot = null;
    }
    this.container.replaceChildren();
  }

  // ------------------------------------------------------------------------ loading

  private async load(): Promise<void> {
    const session = this.session;
    if (session === null) return;
    const generation = ++this.generation;
    this.busy = true;
    try {
      const answer = await this.api.getHistory(session);
      if (generation !== this.generation) return;
      this.polledTo = answer.last_step;
      this.replace(mergeHistory(emptyHistory(), historyOf(answer), this.maxRows), "");
    } catch (error) {
      if (generation !== this.generation) return;
      this.setStatus(error instanceof Error ? error.message : String(error));
    } finally {
      if (generation === this.generation) this.busy = false;
    }
  }

  /** The session was reset: forget what is held and load it again. */
  private restart(): void {
    void this.reload();
  }

  private schedulePolling(): void {
    const wanted = this.isLive && this.session !== null && this.pollMs > 0;
    if (wanted && this.pollTimer === null) {
      this.pollTimer = setInterval(() => void this.poll(), this.pollMs);
    } else if (!wanted && this.pollTimer !== null) {
      clearInterval(this.pollTimer);
      this.pollTimer = null;
    }
  }

  /** The steps after the newest the server has answered for (all of them before the first). */
  private async poll(): Promise<void> {
    const session = this.session;
    if (session === null || this.busy) return;
    const generation = this.generation;
    const since = this.polledTo;
    this.busy = true;
    try {
      const answer = await this.api.getHistory(session, since ?? undefined);
      if (generation !== this.generation) return;
      if (since !== null && (answer.last_step === null || answer.last_step < since)) {
        this.busy = false;
        this.restart(); // the server has fewer steps than it had: a reset
        return;
      }
      this.polledTo = answer.last_step;
      if (answer.steps.length > 0) {
        this.data = appendHistory(this.data, historyOf(answer), this.maxRows);
        this.changed();
      }
    } catch {
      // a lost poll is retried at the next tick; the frames go on meanwhile
    } finally {
      if (generation === this.generation) this.busy = false;
    }
  }

  // ------------------------------------------------------------------------ drawing

  private replace(history: History, status: string): void {
    this.data = history;
    this.setStatus(status);
    this.changed();
  }

  /** A message for the user ("" for none); without one, a session with no steps says so. */
  private setStatus(message: string): void {
    this.message = message;
    this.showStatus();
  }

  private showStatus(): void {
    const empty = this.session !== null && this.data.steps.length === 0;
    const shown = this.message !== "" ? this.message : empty ? "No steps yet." : "";
    if (this.status.textContent !== shown) this.status.textContent = shown;
    this.status.hidden = shown === "";
  }

  private changed(): void {
    this.onHistory?.(this.data);
    if (this.drawQueued) return;
    this.drawQueued = true;
    const draw = (): void => {
      this.drawQueued = false;
      this.render();
    };
    if (typeof requestAnimationFrame === "function") requestAnimationFrame(draw);
    else setTimeout(draw, 0);
  }

  private render(): void {
    this.showStatus();
    for (const chart of this.charts) {
      const shown = specFor(chart.spec, this.data);
      const values = hasValues(this.data[shown.figure]);
      if (shown !== chart.shown) {
        chart.shown = shown;
        chart.plot?.destroy(); // another figure: other scales and colours
        chart.plot = null;
      }
      chart.figure.dataset.figure = shown.figure;
      chart.title.textContent = plotTitle(shown);
      chart.empty.textContent = this.session !== null && !values ? shown.missing : "";
      chart.empty.hidden = !(this.session !== null && !values);
      chart.canvas.hidden = !values;
      if (!values) continue;
      const data = plotData(this.data, shown);
      if (chart.plot === null) {
        chart.plot = this.makePlot(chart, data);
      } else {
        chart.plot.setData(data);
      }
    }
    this.resize();
    this.captions();
  }

  private makePlot(chart: Chart, data: [number[], (number | null)[]]): uPlot {
    const spec = chart.shown;
    const width = Math.max(120, Math.floor(chart.canvas.clientWidth) || 300);
    const axis = {
      stroke: "#5b6475",
      font: "11px system-ui, sans-serif",
      grid: { stroke: "#e5e7eb", width: 1 },
      ticks: { stroke: "#d8dce3", width: 1, size: 4 },
    };
    const options: uPlot.Options = {
      width,
      height: this.chartHeight,
      legend: { show: false },
      padding: [6, 8, 0, 0],
      cursor: {
        y: false,
        drag: { x: false, y: false, setScale: false },
        points: { size: 6 },
      },
      scales: {
        x: { time: false },
        y: { range: (_u: uPlot, _min: number, max: number) => yRange(spec, max) },
      },
      axes: [
        { ...axis, size: 26, values: (_u: uPlot, splits: number[]) => splits.map(formatTick) },
        { ...axis, size: 38, values: (_u: uPlot, splits: number[]) => splits.map(formatTick) },
      ],
      series: [{}, { stroke: spec.colour, width: 1.5, points: { show: false }, spanGaps: false }],
      hooks: {
        draw: [(u: uPlot) => this.drawCursor(u)],
        setCursor: [
          (u: uPlot) => {
            const index = u.cursor.idx;
            chart.hoverIndex = index === null || index === undefined ? null : index;
            this.caption(chart);
          },
        ],
      },
    };
    const plot = new uPlot(options, data, chart.canvas);
    plot.over.addEventListener("click", () => {
      const left = plot.cursor.left;
      if (left === undefined || left < 0) return;
      const step = Math.round(plot.posToVal(left, "x"));
      if (Number.isFinite(step)) this.onSeek?.(Math.max(0, step));
    });
    return plot;
  }

  /** The time slider's step: a line across the plotting area. */
  private drawCursor(u: uPlot): void {
    const step = this.cursorStep;
    if (step === null) return;
    const x = Math.round(u.valToPos(step, "x", true));
    const { left, top, width, height } = u.bbox;
    if (x < left || x > left + width) return;
    const ctx = u.ctx;
    ctx.save();
    ctx.strokeStyle = "#1d2330";
    ctx.lineWidth = Math.max(1, uPlot.pxRatio);
    ctx.setLineDash([4 * uPlot.pxRatio, 3 * uPlot.pxRatio]);
    ctx.beginPath();
    ctx.moveTo(x + 0.5, top);
    ctx.lineTo(x + 0.5, top + height);
    ctx.stroke();
    ctx.restore();
  }

  private captions(): void {
    for (const chart of this.charts) this.caption(chart);
  }

  /** The caption's value: at the hovered step, else the cursor's, else the newest. */
  private caption(chart: Chart): void {
    const steps = this.data.steps;
    let index = chart.hoverIndex;
    if (index === null && this.cursorStep !== null) index = indexAtStep(steps, this.cursorStep);
    if (index === null || index < 0) index = steps.length - 1;
    const value = index >= 0 ? (this.data[chart.shown.figure][index] ?? null) : null;
    const text = index >= 0 ? `${formatValue(chart.shown, value)} · step ${(steps[index] as number) + 1}` : "";
    if (chart.value.textContent !== text) chart.value.textContent = text;
  }
}
