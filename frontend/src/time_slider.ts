/**
 * The time slider: a range input over the rows of a session's history (one per step, or every
 * stride-th step of a long run), labelled "step k / n · t", to scrub a finished session, or a
 * live one back and forth, and a play button that replays it. It says which step and which row
 * of the history is shown (`onScrub`); the dashboard marks that step on the plots and redraws the
 * path up to it (`pathUpTo`, `poseAt`).
 *
 * At the newest row the slider follows the session: new rows keep it at the end. Elsewhere it
 * stays on its step as rows come in.
 */

import type { Pose3 } from "./model";
import { type History, indexAtStep, lastStep } from "./plots";
import { formatDuration } from "./stats";

/** "step 12 / 340 · 5.2 s": the row's step (counted from 1, as the stats count steps), the
 * steps so far, and the robot time at that step. */
export function sliderLabel(history: History, index: number): string {
  const last = lastStep(history);
  if (last === null || index < 0) return "no steps yet";
  const row = Math.min(index, history.steps.length - 1);
  const step = history.steps[row] as number;
  const time = history.robot_time_s[row];
  const when = time !== null && time !== undefined && Number.isFinite(time) ? ` · ${formatDuration(time)}` : "";
  return `step ${step + 1} / ${last + 1}${when}`;
}

/** Rows to advance per tick so that playing the whole history takes about `seconds`. */
export function playStride(rows: number, seconds: number, tickMs: number): number {
  const ticks = Math.max(1, (seconds * 1000) / Math.max(1, tickMs));
  return Math.max(1, Math.ceil(rows / ticks));
}

/** The best path up to row `index` (inclusive) as x, y pairs, rows without a pose left out. */
export function pathUpTo(history: History, index: number): Float64Array {
  const end = Math.min(index, history.pose.length - 1);
  const points: number[] = [];
  for (let i = 0; i <= end; i += 1) {
    const pose = history.pose[i];
    if (pose !== null && pose !== undefined) points.push(pose[0], pose[1]);
  }
  return Float64Array.from(points);
}

/** The true path up to row `index` (inclusive), x, y pairs: in the simulator. */
export function truthUpTo(history: History, index: number): Float64Array {
  const end = Math.min(index, history.truth.length - 1);
  const points: number[] = [];
  for (let i = 0; i <= end; i += 1) {
    const xy = history.truth[i];
    if (xy !== null && xy !== undefined) points.push(xy[0], xy[1]);
  }
  return Float64Array.from(points);
}

/** The best pose at row `index`, or the nearest before it that has one; null if none. */
export function poseAt(history: History, index: number): Pose3 | null {
  for (let i = Math.min(index, history.pose.length - 1); i >= 0; i -= 1) {
    const pose = history.pose[i];
    if (pose !== null && pose !== undefined) return pose;
  }
  return null;
}

export interface TimeSliderOptions {
  /** How long playing the whole history takes (s). */
  playSeconds?: number;
  /** Milliseconds between two steps of play. */
  tickMs?: number;
}

export class TimeSlider {
  /**
   * The user moved the slider, `seek` was called, or play moved on: the row's `step`, its index in
   * the history's columns (`pose[poseIndex]`), and whether it is the newest row (the live map).
   */
  onScrub: ((step: number, poseIndex: number, atEnd: boolean) => void) | null = null;
  readonly root: HTMLElement;
  readonly input: HTMLInputElement;
  readonly label: HTMLElement;
  readonly playButton: HTMLButtonElement;

  private history: History | null = null;
  private row = -1;
  private following = true;
  private timer: ReturnType<typeof setInterval> | null = null;
  private readonly playSeconds: number;
  private readonly tickMs: number;

  constructor(container: HTMLElement, options: TimeSliderOptions = {}) {
    this.playSeconds = options.playSeconds ?? 20;
    this.tickMs = options.tickMs ?? 50;
    const doc = container.ownerDocument;
    this.root = doc.createElement("div");
    this.root.className = "time-slider";
    this.playButton = doc.createElement("button");
    this.playButton.type = "button";
    this.playButton.className = "time-slider-play";
    this.playButton.dataset.testid = "time-slider-play";
    this.playButton.addEventListener("click", () => (this.playing ? this.pause() : this.play()));
    this.input = doc.createElement("input");
    this.input.type = "range";
    this.input.min = "0";
    this.input.step = "1";
    this.input.dataset.testid = "time-slider";
    this.input.setAttribute("aria-label", "Step of the session shown");
    this.input.addEventListener("input", () => {
      const index = Number(this.input.value); // before pause() shows the row it was at
      this.pause();
      this.moveTo(index);
    });
    this.label = doc.createElement("output");
    this.label.className = "time-slider-label";
    this.label.dataset.testid = "time-slider-label";
    this.root.append(this.playButton, this.input, this.label);
    container.append(this.root);
    this.show();
  }

  /** The row shown (-1: none). */
  get index(): number {
    return this.row;
  }

  /** The step shown, or null. */
  get step(): number | null {
    return this.history !== null && this.row >= 0 ? (this.history.steps[this.row] ?? null) : null;
  }

  /** At the newest row: new rows keep the slider there. */
  get atEnd(): boolean {
    return this.following;
  }

  get playing(): boolean {
    return this.timer !== null;
  }

  /** Take the history (the same or a grown one): at the end the slider stays at the end, else on
   * its step. Calls no `onScrub`. */
  load(history: History): void {
    const step = this.step;
    this.history = history;
    const rows = history.steps.length;
    if (rows === 0) {
      this.row = -1;
      this.following = true;
      this.pause();
    } else if (this.following || step === null) {
      this.row = rows - 1;
      this.following = true;
    } else {
      this.row = indexAtStep(history.steps, step);
    }
    this.show();
  }

  /** Forget the history (no session). */
  clear(): void {
    this.pause();
    this.history = null;
    this.row = -1;
    this.following = true;
    this.show();
  }

  /** Show the row at `step` (the last one at or before it), as if the user had moved there. */
  seek(step: number): void {
    if (this.history === null || this.history.steps.length === 0) return;
    this.moveTo(indexAtStep(this.history.steps, step));
  }

  /** Replay from the row shown (from the start when at the end) to the end. */
  play(): void {
    const history = this.history;
    if (this.playing || history === null || history.steps.length < 2) return;
    if (this.following) this.moveTo(0);
    this.timer = setInterval(() => {
      const current = this.history;
      if (current === null) return this.pause();
      const rows = current.steps.length;
      const next = Math.min(rows - 1, this.row + playStride(rows, this.playSeconds, this.tickMs));
      this.moveTo(next);
      if (next >= rows - 1) this.pause();
    }, this.tickMs);
    this.show();
  }

  pause(): void {
    if (this.timer !== null) {
      clearInterval(this.timer);
      this.timer = null;
    }
    this.show();
  }

  private moveTo(index: number): void {
    const history = this.history;
    if (history === null || history.steps.length === 0 || !Number.isFinite(index)) return;
    const rows = history.steps.length;
    this.row = Math.max(0, Math.min(rows - 1, Math.round(index)));
    this.following = this.row === rows - 1;
    this.show();
    this.onScrub?.(history.steps[this.row] as number, this.row, this.following);
  }

  private show(): void {
    const history = this.history;
    const rows = history?.steps.length ?? 0;
    this.input.max = String(Math.max(0, rows - 1));
    this.input.value = String(Math.max(0, this.row));
    this.input.disabled = rows === 0;
    const text = history !== null ? sliderLabel(history, this.row) : "no steps yet";
    if (this.label.textContent !== text) this.label.textContent = text;
    this.input.setAttribute("aria-valuetext", text);
    this.playButton.disabled = rows < 2;
    const playText = this.playing ? "Pause" : "Play";
    if (this.playButton.textContent !== playText) this.playButton.textContent = playText;
    this.playButton.setAttribute("aria-pressed", String(this.playing));
  }
}
