/** Mouse on the map: wheel zooms at the cursor, dragging pans, the cursor's world coordinates. */

import type { Renderer } from "./renderer";
import { formatPoint } from "./view";

export function attachCanvasInput(renderer: Renderer, coords: HTMLElement): void {
  const canvas = renderer.canvas;
  const view = renderer.view;
  let drag: { x: number; y: number; id: number } | null = null;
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
    drag = { ...local(event), id: event.pointerId };
    canvas.setPointerCapture(event.pointerId);
    canvas.classList.add("panning");
  });
  canvas.addEventListener("pointermove", (event) => {
    const p = local(event);
    coords.textContent = formatPoint(renderer.screenToMap(p));
    if (drag === null || drag.id !== event.pointerId) return;
    view.panBy(p.x - drag.x, p.y - drag.y);
    drag = { ...p, id: drag.id };
    renderer.invalidate();
  });
  const end = (): void => {
    drag = null;
    canvas.classList.remove("panning");
  };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("pointerleave", () => {
    if (drag === null) coords.textContent = "";
  });
  canvas.addEventListener("dblclick", () => renderer.fit());
}
