/**
 * The shape every canvas layer has, so that the renderer draws a list of them in order and a
 * test can draw one alone: `visible(model)` says whether it has anything to draw now, and
 * `draw(ctx, model, view)` draws it in CSS pixels (the renderer has set the device-pixel scale).
 */

import type { Polyline, Pose3, SessionModel } from "../model";
import type { WorldPlacement } from "../protocol";

/** The map frame → screen affine: x' = a·x + c·y + e, y' = b·x + d·y + f (CSS pixels). */
export interface Affine {
  a: number;
  b: number;
  c: number;
  d: number;
  e: number;
  f: number;
}

/** Which optional layers the user has switched on (the Layers menu). */
export interface LayerToggles {
  world: boolean;
  truth: boolean;
  odometry: boolean;
  particles: boolean;
  scan: boolean;
  trajectory: boolean;
}

/** What the layers draw: the session as the stream built it, and what the page adds to it. */
export interface MapScene {
  readonly session: SessionModel;
  /** The world drawn under the map: the session's, or the picked world before any session. */
  readonly world: WorldPlacement | null;
  /** Where the picked world's robot starts, drawn while no session is shown. */
  readonly previewStart: Pose3 | null;
  readonly toggles: LayerToggles;
  /** The robot link is down: the last known pose is stale. */
  readonly linkLost: boolean;
  /** A step picked on the time slider: the paths up to it and the pose at it; null: the latest. */
  readonly scrub: ScrubbedStep | null;
}

/** What the map shows of an earlier step (the tiles stay the latest map: no map per step is kept). */
export interface ScrubbedStep {
  readonly trajectory: Polyline;
  readonly truthPath: Polyline;
  readonly pose: Pose3 | null;
}

/** Where and how big the map frame is drawn this frame. */
export interface LayerView {
  /** Canvas size in CSS pixels. */
  readonly width: number;
  readonly height: number;
  /** CSS pixels per metre. */
  readonly scale: number;
  readonly dpr: number;
  readonly m: Affine;
  /** Quarter turns of the display rotation (see Renderer). */
  readonly quarterTurns: number;
  /** Ask for another frame: something is still loading or painting. */
  redraw(): void;
}

export interface Layer {
  readonly name: string;
  visible(model: MapScene): boolean;
  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void;
}

/** A point of the map frame on the screen. */
export function screenX(m: Affine, x: number, y: number): number {
  return m.a * x + m.c * y + m.e;
}

export function screenY(m: Affine, x: number, y: number): number {
  return m.b * x + m.d * y + m.f;
}
