/**
 * Mouse and touch on the map: wheel or two fingers zoom (pinch), dragging with one pans, the cursor's world
 * coordinates; a tap (a press that barely moves) with a tool on ("Go to", "Measure"), or a
 * shift+click, picks a point of the map frame.
 */

import type { Renderer } from "./renderer";
import { formatPoint, type Point } from "./view";

/** A press that moved less than this (CSS pixels) before its release is a tap, not a pan. */
export const TAP_SLOP_PX = 5;

/** Whether a press at `down` released at `up` is a tap. */
export function isTap(down: Point, up: Point, slopPx = TAP_SLOP_PX): boolean {
  return Math.hypot(up.x - down.x, up.y - down.y) < slopPx;
}

export interface Picking {
  /** Whether a plain tap picks a point (a tool is on); shift+click always does. */
  active(): boolean;
  /** The map-frame point picked; `shift`: picked with shift held (a go-to without the tool). */
  pick(point: Point, shift: boolean): void;
}

/** The zoom factor and the pan of a two-finger gesture from its last positions to its new ones. */
export function pinchStep(
  before: readonly [Point, Point],
  after: readonly [Point, Point],
): { factor: number; anchor: Point; dx: number; dy: number } {
  const gap = (p: readonly [Point, Point]): number => Math.hypot(p[1].x - p[0].x, p[1].y - p[0].y);
  const mid = (p: readonly [Point, Point]): Point => ({ x: (p[0].x + p[1].x) / 2, y: (p[0].y + p[1].y) / 2 });
  const was = mid(before);
  const now = mid(after);
  const factor = gap(before) > 1 ? gap(after) / gap(before) : 1;
  return { factor, anchor: now, dx: now.x - was.x, dy: now.y - was.y };
}

export function attachCanvasInput(renderer: Renderer, coords: HTMLElement, picking: Picking | null = null): void {
  const canvas = renderer.canvas;
  const view = renderer.view;
  /** Where each pointer on the canvas is now (CSS pixels); two of them pinch. */
  const pointers = new Map<number, Point>();
  /** The press that may still be a tap: the first pointer, while no second one came. */
  let press: { id: number; down: Point; shift: boolean } | null = null;
  const local = (event: MouseEvent): Point => {
    const rect = canvas.getBoundingClientRect();
    return { x: event.clientX - rect.left, y: event.clientY - rect.top };
  };
  canvas.addEventListener(
    "wheel",
    (event) => {
      event.preventDefault();
      const lines = event.deltaMode === 1 ? 16 : event.deltaMode === 2 ? 400 : 1;
      const factor = Math.exp(-event.deltaY * lines * 0.0015);
      view.zoomAt(local(event), factor);
      renderer.invalidate();
    },
    { passive: false },
  );
  canvas.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    const p = local(event);
    pointers.set(event.pointerId, p);
    canvas.setPointerCapture(event.pointerId);
    canvas.classList.add("panning");
    press = pointers.size === 1 ? { id: event.pointerId, down: p, shift: event.shiftKey } : null;
  });
  canvas.addEventListener("pointermove", (event) => {
    const p = local(event);
    coords.textContent = formatPoint(renderer.screenToMap(p));
    const last = pointers.get(event.pointerId);
    if (last === undefined) return;
    if (pointers.size === 1) {
      view.panBy(p.x - last.x, p.y - last.y);
    } else if (pointers.size === 2) {
      const [a, b] = [...pointers.entries()];
      if (a === undefined || b === undefined) return;
      const before: [Point, Point] = [a[1], b[1]];
      const after: [Point, Point] = a[0] === event.pointerId ? [p, b[1]] : [a[1], p];
      const step = pinchStep(before, after);
      view.panBy(step.dx, step.dy);
      view.zoomAt(step.anchor, step.factor);
    }
    pointers.set(event.pointerId, p);
    renderer.invalidate();
  });
  const end = (event: PointerEvent): void => {
    pointers.delete(event.pointerId);
    if (pointers.size === 0) canvas.classList.remove("panning");
  };
  canvas.addEventListener("pointerup", (event) => {
    const moved = pointers.get(event.pointerId);
    end(event);
    const tap = press;
    if (tap === null || tap.id !== event.pointerId || picking === null) return;
    press = null;
    const up = local(event);
    if ((tap.shift || picking.active()) && isTap(tap.down, up)) {
      // a tap does not pan: undo the pixel or two it may have moved
      if (moved !== undefined && (moved.x !== tap.down.x || moved.y !== tap.down.y)) {
        view.panBy(tap.down.x - moved.x, tap.down.y - moved.y);
        renderer.invalidate();
      }
      picking.pick(renderer.screenToMap(tap.down), tap.shift && !picking.active());
    }
  });
  canvas.addEventListener("pointercancel", (event) => {
    end(event);
    press = null;
  });
  canvas.addEventListener("pointerleave", () => {
    if (pointers.size === 0) coords.textContent = "";
  });
  canvas.addEventListener("dblclick", () => renderer.fit());
}
