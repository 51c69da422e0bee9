/** The time slider: its label, the path up to a step, and how it follows, scrubs and plays. */

import assert from "node:assert/strict";
import { describe, test } from "node:test";

import type { SessionHistory } from "../src/api";
import { type History, historyOf, mergeHistory } from "../src/plots";
import { pathUpTo, playStride, poseAt, sliderLabel, TimeSlider, truthUpTo } from "../src/time_slider";
import { fakeContainer, type FakeElement } from "./support/fake_dom";

function history(steps: number[], times?: (number | null)[]): History {
  const answer: SessionHistory = {
    session: "s1",
    live: false,
    stride: 1,
    max_rows: 20_000,
    last_step: steps.length > 0 ? (steps[steps.length - 1] as number) : null,
    steps,
    robot_time_s: times ?? steps.map((s) => s * 0.5),
    position_error_m: steps.map(() => 0.01),
    effective_sample_size: steps.map(() => 10),
    coverage: steps.map(() => 0.5),
    scans_per_s: steps.map(() => 40),
    known_area_m2: steps.map(() => 1),
    pose: steps.map((s) => [s, 2 * s, 0.1 * s] as [number, number, number]),
    truth: steps.map((s) => [s + 0.5, 0] as [number, number]),
  };
  return historyOf(answer);
}

function slider(): { widget: TimeSlider; input: FakeElement; label: FakeElement; play: FakeElement; scrubs: [number, number, boolean][] } {
  const { element, html } = fakeContainer();
  const widget = new TimeSlider(html, { playSeconds: 1, tickMs: 1 });
  const scrubs: [number, number, boolean][] = [];
  widget.onScrub = (step, index, atEnd) => scrubs.push([step, index, atEnd]);
  const input = element.find("time-slider");
  const label = element.find("time-slider-label");
  const play = element.find("time-slider-play");
  assert.ok(input && label && play);
  return { widget, input, label, play, scrubs };
}

describe("sliderLabel", () => {
  test("step k / n · robot time", () => {
    const h = history([0, 1, 2, 3], [0, 2.5, 61, 3700]);
    assert.equal(sliderLabel(h, 0), "step 1 / 4 · 0.0 s");
    assert.equal(sliderLabel(h, 1), "step 2 / 4 · 2.5 s");
    assert.equal(sliderLabel(h, 2), "step 3 / 4 · 1 min 01 s");
    assert.equal(sliderLabel(h, 3), "step 4 / 4 · 1 h 02 min");
  });
  test("a thinned history counts the steps, not the rows; no time, no time shown", () => {
    const h = history([0, 8, 16, 21], [null, null, null, null]);
    assert.equal(sliderLabel(h, 2), "step 17 / 22");
    assert.equal(sliderLabel(history([]), -1), "no steps yet");
  });
});

describe("the path at a step", () => {
  test("poses up to the row, rows without one left out", () => {
    const h = history([0, 1, 2, 3]);
    h.pose[1] = null;
    assert.deepEqual([...pathUpTo(h, 2)], [0, 0, 2, 4]);
    assert.deepEqual([...pathUpTo(h, 10)], [0, 0, 2, 4, 3, 6]);
    assert.deepEqual([...pathUpTo(h, -1)], []);
    assert.deepEqual([...truthUpTo(h, 1)], [0.5, 0, 1.5, 0]);
    assert.deepEqual(poseAt(h, 3), [3, 6, 0.30000000000000004]);
    assert.deepEqual(poseAt(h, 1), [0, 0, 0], "the nearest pose before");
    assert.equal(poseAt(history([]), 0), null);
  });
  test("play covers the history in about the time asked", () => {
    assert.equal(playStride(100, 20, 50), 1);
    assert.equal(playStride(20_000, 20, 50), 50);
    assert.equal(playStride(0, 20, 50), 1);
  });
});

describe("TimeSlider", () => {
  test("a range input over the rows, at the end when loaded, without scrubbing", () => {
    const { widget, input, label, play, scrubs } = slider();
    assert.equal(input.type, "range");
    assert.equal(input.disabled, true);
    assert.equal(label.textContent, "no steps yet");
    widget.load(history([0, 1, 2, 3, 4]));
    assert.equal(input.disabled, false);
    assert.equal(input.max, "4");
    assert.equal(input.value, "4");
    assert.equal(label.textContent, "step 5 / 5 · 2.0 s");
    assert.equal(input.getAttribute("aria-valuetext"), "step 5 / 5 · 2.0 s");
    assert.equal(play.disabled, false);
    assert.equal(widget.atEnd, true);
    assert.deepEqual(scrubs, []);
  });
  test("moving it scrubs; at the end it follows new rows, elsewhere it keeps its step", () => {
    const { widget, input, label, scrubs } = slider();
    widget.load(history([0, 1, 2, 3, 4]));
    input.value = "2";
    input.dispatch("input");
    assert.deepEqual(scrubs, [[2, 2, false]]);
    assert.equal(label.textContent, "step 3 / 5 · 1.0 s");
    widget.load(mergeHistory(history([0, 1, 2, 3, 4]), history([5, 6])));
    assert.equal(widget.step, 2, "keeps its step as rows come in");
    assert.equal(label.textContent, "step 3 / 7 · 1.0 s");
    input.value = "6";
    input.dispatch("input");
    assert.deepEqual(scrubs[1], [6, 6, true]);
    widget.load(history([0, 1, 2, 3, 4, 5, 6, 7]));
    assert.equal(widget.step, 7, "follows at the end");
    assert.equal(scrubs.length, 2, "loading never scrubs");
  });
  test("seek goes to the row at or before a step (a click on a plot)", () => {
    const { widget, scrubs } = slider();
    widget.load(history([0, 4, 8, 12]));
    widget.seek(9);
    assert.deepEqual(scrubs, [[8, 2, false]]);
    widget.seek(100);
    assert.deepEqual(scrubs[1], [12, 3, true]);
    widget.load(history([0, 2, 4, 6, 8, 10]));
    assert.equal(widget.step, 10);
  });
  test("a thinned history keeps the step shown", () => {
    const { widget, input } = slider();
    widget.load(history([0, 1, 2, 3, 4, 5]));
    input.value = "3";
    input.dispatch("input");
    widget.load(history([0, 2, 4, 5]));
    assert.equal(widget.step, 2);
    assert.equal(widget.index, 1);
  });
  test("play replays from the start to the end, then stops", async () => {
    const { widget, play, scrubs } = slider();
    widget.load(history([0, 1, 2, 3]));
    play.dispatch("click");
    assert.equal(widget.playing, true);
    assert.equal(play.textContent, "Pause");
    for (let i = 0; i < 100 && widget.playing; i += 1) await new Promise((resolve) => setTimeout(resolve, 2));
    assert.equal(widget.playing, false);
    assert.equal(play.textContent, "Play");
    assert.deepEqual(
      scrubs.map(([step]) => step),
      [0, 1, 2, 3],
    );
    assert.deepEqual(scrubs[scrubs.length - 1], [3, 3, true]);
  });
  test("moving the slider pauses play; clear forgets the history", () => {
    const { widget, input } = slider();
    widget.load(history([0, 1, 2, 3, 4, 5, 6, 7, 8, 9]));
    widget.play();
    input.value = "5";
    input.dispatch("input");
    assert.equal(widget.playing, false);
    assert.equal(widget.step, 5);
    widget.clear();
    assert.equal(widget.step, null);
    assert.equal(input.disabled, true);
  });
});
