/**
 * The robot: a disc of its footprint with a heading line, at the estimated pose (or, before a
 * run, at the picked world's start). While the robot link is down the estimate is stale and the
 * robot is drawn grey with a dashed amber rim, so a lost robot shows where the eye is. The true
 * pose (simulator) is a dashed green ghost, in its own layer.
 */

import type { Pose3 } from "../model";
import type { Layer, LayerView, MapScene } from "./layer";

/** The virtual EV3's footprint (backend RobotGeometry). */
export const ROBOT_RADIUS_M = 0.07;

interface RobotStyle {
  fill: string | null;
  rim: string;
  dash: number[];
  heading: string;
  headingWidth: number;
}

export const ROBOT_STYLES = {
  estimate: { fill: "rgba(200, 16, 46, 0.25)", rim: "#c8102e", dash: [], heading: "#c8102e", headingWidth: 3 },
  stale: { fill: "rgba(100, 116, 139, 0.35)", rim: "#d97706", dash: [5, 3], heading: "#64748b", headingWidth: 3 },
  ghost: { fill: null, rim: "#15803d", dash: [4, 3], heading: "#15803d", headingWidth: 2 },
} satisfies Record<string, RobotStyle>;

function drawRobot(ctx: CanvasRenderingContext2D, pose: Readonly<Pose3>, view: LayerView, style: RobotStyle): void {
  const m = view.m;
  const x = m.a * pose[0] + m.c * pose[1] + m.e;
  const y = m.b * pose[0] + m.d * pose[1] + m.f;
  const r = Math.max(5, ROBOT_RADIUS_M * view.scale);
  const ux = Math.cos(pose[2]);
  const uy = Math.sin(pose[2]);
  const hx = x + ((m.a * ux + m.c * uy) / view.scale) * r * 1.5;
  const hy = y + ((m.b * ux + m.d * uy) / view.scale) * r * 1.5;
  ctx.beginPath();
  ctx.arc(x, y, r, 0, 2 * Math.PI);
  if (style.fill !== null) {
    ctx.fillStyle = style.fill;
    ctx.fill();
  }
  ctx.setLineDash(style.dash);
  ctx.lineWidth = 2;
  ctx.strokeStyle = style.rim;
  ctx.stroke();
  ctx.setLineDash([]);
  ctx.beginPath();
  ctx.moveTo(x, y);
  ctx.lineTo(hx, hy);
  ctx.lineWidth = style.headingWidth;
  ctx.strokeStyle = style.heading;
  ctx.stroke();
}

/** The pose the layer draws: the estimate, or the start of a picked world before any session. */
function shownPose(model: MapScene): Readonly<Pose3> | null {
  if (model.scrub !== null) return model.scrub.pose;
  if (model.session.pose !== null) return model.session.pose;
  return model.session.sessionId === null && model.world !== null ? model.previewStart : null;
}

export class RobotLayer implements Layer {
  readonly name = "robot";

  visible(model: MapScene): boolean {
    return shownPose(model) !== null;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    const stale = model.linkLost && model.session.pose !== null && model.scrub === null;
    drawRobot(ctx, shownPose(model) as Pose3, view, stale ? ROBOT_STYLES.stale : ROBOT_STYLES.estimate);
  }
}

export class TruthRobotLayer implements Layer {
  readonly name = "truth-robot";

  visible(model: MapScene): boolean {
    return model.toggles.truth && model.session.truth !== null && model.scrub === null;
  }

  draw(ctx: CanvasRenderingContext2D, model: MapScene, view: LayerView): void {
    drawRobot(ctx, model.session.truth as Pose3, view, ROBOT_STYLES.ghost);
  }
}
