/**
 * Mouse and touch on the map: wheel zooms at the cursor, dragging pans, the cursor's world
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

export function attachCanvasInput(renderer: Renderer, coords: HTMLElement, picking: Picking | null = null): void {
  const canvas = renderer.canvas;
  const view = renderer.view;
  let drag: { x: number; y: number; id: number; down: Point; shift: boolean } | null = null;
  const local = (event: MouseEvent): { x: number; y: number } => {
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
    drag = { ...p, id: event.pointerId, down: p, shift: event.shiftKey };
    canvas.setPointerCapture(event.pointerId);
    canvas.classList.add("panning");
  });
  canvas.addEventListener("pointermove", (event) => {
    const p = local(event);
    coords.textContent = formatPoint(renderer.screenToMap(p));
    if (drag === null || drag.id !== event.pointerId) return;
    view.panBy(p.x - drag.x, p.y - drag.y);
    drag = { ...drag, ...p };
    renderer.invalidate();
  });
  const end = (): void => {
    drag = null;
    canvas.classList.remove("panning");
  };
  canvas.addEventListener("pointerup", (event) => {
    const press = drag;
    end();
    if (press === null || press.id !== event.pointerId || picking === null) return;
    const up = local(event);
    if ((press.shift || picking.active()) && isTap(press.down, up)) {
      // a tap does not pan: undo the pixel or two it may have moved
      if (press.x !== press.down.x || press.y !== press.down.y) {
        view.panBy(press.down.x - press.x, press.down.y - press.y);
        renderer.invalidate();
      }
      picking.pick(renderer.screenToMap(press.down), press.shift && !picking.active());
    }
  });
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("pointerleave", () => {
    if (drag === null) coords.textContent = "";
  });
  canvas.addEventListener("dblclick", () => renderer.fit());
}
