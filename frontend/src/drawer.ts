/**
 * On a phone the panels fold into a drawer: the header's ☰ opens it over the map, its close button, the
 * backdrop or Escape close it. On a wide screen the same panels are the sidebar and none of
 * this shows (style.css decides by the width); the toolbar's Layers button works the same way.
 */

export interface Drawer {
  open(): void;
  close(): void;
  readonly isOpen: boolean;
}

export function attachDrawer(
  toggle: HTMLButtonElement,
  closeButton: HTMLButtonElement,
  backdrop: HTMLElement,
  body: HTMLElement,
): Drawer {
  const set = (open: boolean): void => {
    body.classList.toggle("drawer-open", open);
    toggle.setAttribute("aria-expanded", String(open));
    backdrop.hidden = !open;
  };
  toggle.addEventListener("click", () => set(!body.classList.contains("drawer-open")));
  backdrop.addEventListener("click", () => set(false));
  closeButton.addEventListener("click", () => set(false));
  window.addEventListener("keydown", (event) => {
    if (event.key === "Escape" && body.classList.contains("drawer-open")) set(false);
  });
  return {
    open: () => set(true),
    close: () => set(false),
    get isOpen() {
      return body.classList.contains("drawer-open");
    },
  };
}

/** A button that shows and hides a part of the toolbar (a class on the toolbar). */
export function attachDisclosure(button: HTMLButtonElement, owner: HTMLElement, className: string): void {
  button.addEventListener("click", () => {
    const shown = owner.classList.toggle(className);
    button.setAttribute("aria-expanded", String(shown));
  });
}
