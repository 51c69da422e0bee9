/**
 * Driving by hand: hold-to-drive on the keys (W/A/S/D, the arrows) and on the drive pad's
 * buttons (mouse and touch). A tap sends one command; a hold sends it again every REPEAT_MS
 * (the server keeps at most one command waiting, so repeats never pile up) and its release
 * sends `stop`, which drops what waits and brakes the robot. Space is stop at any time.
 */

import { isActivatable, isFormField, keyToCommand, type TeleopCommand } from "./controls";
import type { TeleopReport } from "./protocol";

/** A press held longer than this is a hold: it repeats, and its release stops the robot. */
export const HOLD_AFTER_MS = 300;
/** How often a held command is sent again. */
export const REPEAT_MS = 200;

export type DriveCommand = Exclude<TeleopCommand, "stop">;

export interface DriveTimers {
  setTimeout(work: () => void, delayMs: number): number;
  clearTimeout(handle: number): void;
}

/** One command held at a time; a second press takes over from the first. */
export class HoldToDrive {
  private held: DriveCommand | null = null;
  private timer: number | null = null;
  private repeated = false;

  constructor(
    private readonly send: (command: TeleopCommand) => void,
    private readonly timers: DriveTimers,
  ) {}

  get holding(): DriveCommand | null {
    return this.held;
  }

  press(command: TeleopCommand): void {
    if (command === "stop") {
      this.cancel();
      this.send("stop");
      return;
    }
    if (this.held === command) return; // the key's own auto-repeat: the timer repeats
    this.cancel();
    this.held = command;
    this.repeated = false;
    this.send(command);
    const repeat = (): void => {
      if (this.held !== command) return;
      this.repeated = true;
      this.send(command);
      this.timer = this.timers.setTimeout(repeat, REPEAT_MS);
    };
    this.timer = this.timers.setTimeout(repeat, HOLD_AFTER_MS);
  }

  /** The key or button of `command` was let go (another one's release changes nothing). */
  release(command: TeleopCommand): void {
    if (this.held !== command) return;
    const wasHold = this.repeated;
    this.cancel();
    if (wasHold) this.send("stop");
  }

  /** Stop repeating without sending anything (the page lost focus, the session went away). */
  cancel(): void {
    if (this.timer !== null) this.timers.clearTimeout(this.timer);
    this.timer = null;
    this.held = null;
    this.repeated = false;
  }
}

/**
 * Hold-to-drive on the keyboard, only while `enabled()`, never while typing in a field; the
 * page losing focus lets go of the held key.
 */
export function listenForDriveKeys(target: Window, enabled: () => boolean, drive: HoldToDrive): () => void {
  const onDown = (event: KeyboardEvent): void => {
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    if (isFormField(event.target)) return;
    if (event.key === " " && isActivatable(event.target)) return; // space presses the button
    const command = keyToCommand(event.key);
    if (command === null || !enabled()) return;
    event.preventDefault(); // arrows and space would scroll the page
    drive.press(command);
  };
  const onUp = (event: KeyboardEvent): void => {
    const command = keyToCommand(event.key);
    if (command !== null) drive.release(command);
  };
  const onBlur = (): void => drive.release(drive.holding ?? "stop");
  target.addEventListener("keydown", onDown);
  target.addEventListener("keyup", onUp);
  target.addEventListener("blur", onBlur);
  return () => {
    target.removeEventListener("keydown", onDown);
    target.removeEventListener("keyup", onUp);
    target.removeEventListener("blur", onBlur);
  };
}

/** The drive pad's buttons: press and hold with a mouse, a pen or a finger. */
export function attachDrivePad(buttons: Record<TeleopCommand, HTMLButtonElement>, drive: HoldToDrive): void {
  for (const [name, button] of Object.entries(buttons) as [TeleopCommand, HTMLButtonElement][]) {
    button.addEventListener("pointerdown", (event) => {
      if (event.button !== 0) return;
      event.preventDefault(); // no focus ring, no text selection, no emulated mouse events
      button.setPointerCapture(event.pointerId);
      drive.press(name);
    });
    const letGo = (): void => drive.release(name);
    button.addEventListener("pointerup", letGo);
    button.addEventListener("pointercancel", letGo);
    button.addEventListener("lostpointercapture", letGo);
    // the keyboard's Enter or Space on a focused pad button: one command
    button.addEventListener("click", (event) => {
      if (event.detail === 0) drive.press(name);
      if (event.detail === 0 && name !== "stop") drive.release(name);
    });
    button.addEventListener("contextmenu", (event) => event.preventDefault()); // a long touch
  }
}

/** The pad's status line: what the robot plays, what waits, and for how long it has been busy. */
export function describeDriving(teleop: TeleopReport | null | undefined): string {
  if (!teleop) return "";
  const parts: string[] = [];
  if (teleop.playing) {
    const busy = typeof teleop.busy_s === "number" && teleop.busy_s > 0 ? ` · ${teleop.busy_s.toFixed(1)} s` : "";
    parts.push(`driving: ${teleop.playing}${busy}`);
  }
  if (teleop.pending) parts.push(`next: ${teleop.pending}`);
  return parts.length > 0 ? parts.join(" · ") : "ready";
}
