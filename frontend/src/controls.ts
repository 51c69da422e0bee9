/**
 * The run controls: which buttons make sense in which session state, and the teleop keys
 * (W/A/S/D and the arrow keys, as in the student project's simulator; Space stops) with the
 * tests that keep them out of form fields. Holding them is drive.ts.
 */

import type { ShownState } from "./session_state";

export type TeleopCommand = "forward" | "back" | "left" | "right" | "stop";

const KEYS: Record<string, TeleopCommand> = {
  w: "forward",
  arrowup: "forward",
  s: "back",
  arrowdown: "back",
  a: "left",
  arrowleft: "left",
  d: "right",
  arrowright: "right",
  " ": "stop",
};

/** The teleop command of a key (`KeyboardEvent.key`), or null. */
export function keyToCommand(key: string): TeleopCommand | null {
  return KEYS[key.toLowerCase()] ?? null;
}

/** Whether typing in this element must not drive the robot. */
export function isFormField(target: EventTarget | null): boolean {
  if (target === null || typeof (target as Element).tagName !== "string") return false;
  const element = target as HTMLElement;
  const tag = element.tagName.toLowerCase();
  if (tag === "textarea" || tag === "select") return true;
  if (tag === "input") {
    const type = ((element as HTMLInputElement).type || "text").toLowerCase();
    return !["button", "checkbox", "radio", "submit", "reset", "file", "range"].includes(type);
  }
  return element.isContentEditable === true;
}

/** Elements that the space bar activates (buttons, links, disclosure summaries). */
export function isActivatable(target: EventTarget | null): boolean {
  if (target === null || typeof (target as Element).tagName !== "string") return false;
  const tag = (target as Element).tagName.toLowerCase();
  return tag === "button" || tag === "a" || tag === "summary";
}

export interface ButtonStates {
  start: boolean;
  pause: boolean;
  step: boolean;
  reset: boolean;
  startLabel: string;
}

/** What each button can do in a session state ("none": no session yet). */
export function buttonStates(state: ShownState, worldSelected: boolean): ButtonStates {
  switch (state) {
    case "running":
      return { start: false, pause: true, step: false, reset: true, startLabel: "Start" };
    case "paused":
      return { start: true, pause: false, step: true, reset: true, startLabel: "Resume" };
    case "created":
      return { start: true, pause: false, step: true, reset: true, startLabel: "Start" };
    case "disconnected": // the robot link was lost: start or step go on once it is back
      return { start: true, pause: false, step: true, reset: true, startLabel: "Resume" };
    case "finished":
    case "failed":
      return { start: worldSelected, pause: false, step: worldSelected, reset: true, startLabel: "New run" };
    default:
      return { start: worldSelected, pause: false, step: worldSelected, reset: false, startLabel: "Start" };
  }
}
