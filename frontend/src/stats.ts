/** The stats panel: the session's figures in words and units, and the progress bar. */

import type { GoalReport, Stats } from "./protocol";

export interface StatsText {
  steps: string;
  rate: string;
  ess: string;
  error: string;
  coverage: string;
  area: string;
  time: string;
  bumps: string;
  rightAngles: string;
  goal: string;
  /** 0…1 towards the step limit. */
  progress: number;
}

const DASH = "–";

function finite(value: number | null | undefined): value is number {
  return typeof value === "number" && Number.isFinite(value);
}

export function formatStats(stats: Stats, maxSteps: number | null, step: number | null): StatsText {
  const steps = finite(stats.steps) ? stats.steps : step !== null ? step + 1 : null;
  const particles = finite(stats.particles) ? stats.particles : null;
  const error = stats.position_error_m;
  return {
    steps: steps === null ? DASH : maxSteps ? `${steps} / ${maxSteps}` : String(steps),
    rate: finite(stats.scans_per_s) ? stats.scans_per_s.toFixed(stats.scans_per_s < 10 ? 1 : 0) : DASH,
    ess: finite(stats.effective_sample_size)
      ? `${stats.effective_sample_size.toFixed(0)}${particles ? ` of ${particles}` : ""}`
      : DASH,
    error: finite(error) ? (error < 1 ? `${(error * 100).toFixed(1)} cm` : `${error.toFixed(2)} m`) : DASH,
    coverage: finite(stats.coverage) ? `${(stats.coverage * 100).toFixed(0)} %` : DASH,
    area: finite(stats.known_area_m2) ? `${stats.known_area_m2.toFixed(2)} m²` : DASH,
    time: finite(stats.robot_time_s) ? formatDuration(stats.robot_time_s) : DASH,
    bumps: finite(stats.bumps) ? String(stats.bumps) : DASH,
    rightAngles: describeRightAngles(stats.right_angle_confidence),
    goal: describeGoal(stats.goal),
    progress: steps !== null && maxSteps ? Math.min(1, steps / maxSteps) : 0,
  };
}

/** How far the right-angle prior weighs in: off in the settings (null), or the engine's
 * confidence that the walls are square, from not at all (0) to fully (1). */
export function describeRightAngles(confidence: number | null | undefined): string {
  if (confidence === null) return "off";
  if (!finite(confidence)) return DASH;
  if (confidence >= 0.995) return "in use";
  if (confidence <= 0.005) return "walls not square";
  return `partly (${(confidence * 100).toFixed(0)} %)`;
}

/** The go-to goal in a few words: "driving, 33 cm to go", "arrived", "unreachable". */
export function describeGoal(goal: GoalReport | null | undefined): string {
  if (goal === null || goal === undefined) return DASH;
  if (goal.status === "driving" && finite(goal.remaining_m)) return `driving, ${(goal.remaining_m * 100).toFixed(0)} cm to go`;
  return goal.status;
}

/** Robot time in words: "12.3 s", "4 min 05 s", "16 h 33 min" (rounded before it is split,
 * so 5999.6 s reads "1 h 40 min", never "99 min 60 s"). */
export function formatDuration(seconds: number): string {
  if (seconds < 59.95) return `${seconds.toFixed(1)} s`;
  const whole = Math.round(seconds);
  if (whole < 3600) {
    return `${Math.floor(whole / 60)} min ${String(whole % 60).padStart(2, "0")} s`;
  }
  const minutes = Math.round(seconds / 60);
  return `${Math.floor(minutes / 60)} h ${String(minutes % 60).padStart(2, "0")} min`;
}

export function showStats(root: Document, text: StatsText): void {
  const set = (id: string, value: string): void => {
    const element = root.getElementById(id);
    if (element !== null && element.textContent !== value) element.textContent = value;
  };
  set("stat-steps", text.steps);
  set("stat-rate", text.rate);
  set("stat-ess", text.ess);
  set("stat-error", text.error);
  set("stat-coverage", text.coverage);
  set("stat-area", text.area);
  set("stat-time", text.time);
  set("stat-bumps", text.bumps);
  set("stat-right-angles", text.rightAngles);
  set("stat-goal", text.goal);
  const bar = root.getElementById("progress-bar");
  if (bar !== null) bar.style.width = `${(text.progress * 100).toFixed(1)}%`;
}
