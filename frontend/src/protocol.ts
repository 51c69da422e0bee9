/**
 * WebSocket protocol v1: the binary frames the server sends (see docs/protocol.md and
 * `decode_frame` in backend/service/frames.py, the reference reader this mirrors).
 *
 * A frame, little-endian:
 *
 *     offset  size  field
 *     0       4     magic "EV3F"
 *     4       1     protocol version (1)
 *     5       1     frame type: 1 snapshot, 2 update, 3 error
 *     6       2     reserved, 0
 *     8       4     M: length of the JSON metadata in bytes (UTF-8)
 *     12      4     B: offset of the binary area from the frame start (a multiple of 8)
 *     16      M     JSON metadata, then zero padding up to B
 *     B       ...   sections, each at an offset from B that is a multiple of 8
 *
 * Sections are typed-array views into the frame's buffer (no copy), looked up by name;
 * names this reader does not know are kept but ignored by the rest of the dashboard.
 */

import { isSessionState, SESSION_STATES, type SessionState } from "./session_state";

export const MAGIC = "EV3F";
export const PROTOCOL_VERSION = 1;
export const HEADER_BYTES = 16;
export const ALIGN = 8;

export type FrameType = "snapshot" | "update" | "error";
const FRAME_TYPES: Record<number, FrameType> = { 1: "snapshot", 2: "update", 3: "error" };

export type DType = "f32" | "f64" | "i32" | "u8";
const ITEM_BYTES: Record<DType, number> = { f32: 4, f64: 8, i32: 4, u8: 1 };

export type TypedArray = Float32Array | Float64Array | Int32Array | Uint8Array;

export interface Section {
  readonly name: string;
  readonly dtype: DType;
  readonly shape: readonly number[];
  readonly data: TypedArray;
}

export interface SectionEntry {
  name: string;
  dtype: DType;
  shape: number[];
  offset: number;
  nbytes: number;
}

export type Pose = readonly [number, number, number];

/** What the service reports about a session's progress (values may be null: unknown). */
export interface Stats {
  steps?: number | null;
  scans_per_s?: number | null;
  effective_sample_size?: number | null;
  particles?: number | null;
  robot_time_s?: number | null;
  known_area_m2?: number | null;
  position_error_m?: number | null;
  coverage?: number | null;
  bumps?: number | null;
  /** The right-angle prior: null when off in the settings, else how far it weighs in (0…1). */
  right_angle_confidence?: number | null;
  /** EV3 sessions: whether the link to the brick is up, and why not. */
  link_connected?: boolean | null;
  link_error?: string | null;
  /** Why a finished session finished: explored, step limit, stopped, end of log; else null. */
  finish_reason?: string | null;
  /** The last go-to goal (map frame), or null when none was given since the run began. */
  goal?: GoalReport | null;
  /** Teleop sessions: the command the robot plays, the one waiting, and how long it has been busy. */
  teleop?: TeleopReport | null;
}

export interface TeleopReport {
  pending: string | null;
  playing: string | null;
  busy_s: number;
}

/** Where a go-to goal stands: `driving` towards it, `arrived`, `unreachable` or `cancelled`. */
export type GoalStatus = "driving" | "arrived" | "unreachable" | "cancelled";

/** A go-to goal as the stats carry it; its planned path is the frame's `goal_path` section. */
export interface GoalReport {
  x: number;
  y: number;
  status: GoalStatus;
  /** Why it is unreachable or was cancelled; null otherwise. */
  detail: string | null;
  /** The length of the planned path still to drive (m), while driving. */
  remaining_m: number | null;
}

/** Where the world image lies relative to the SLAM map frame (simulator snapshots only). */
export interface WorldPlacement {
  id: string;
  image_url: string;
  resolution_m: number;
  origin: [number, number];
  width_px: number;
  height_px: number;
  /** The map frame's pose in the world: world point = map_to_world ⊕ map point. */
  map_to_world: [number, number, number];
}

export interface FrameMeta {
  type: FrameType;
  protocol: number;
  session: string;
  seq: number;
  epoch: number;
  state: SessionState;
  stats: Stats;
  step: number | null;
  t: number | null;
  pose: [number, number, number] | null;
  mean_pose: [number, number, number] | null;
  truth: [number, number, number] | null;
  trajectory_from: number;
  trajectory_length: number;
  tile: { size: number; resolution_m: number; level: number };
  world?: WorldPlacement | null;
  sections: SectionEntry[];
}

export interface ErrorMeta {
  type: "error";
  protocol: number;
  detail: string;
  status?: number;
}

export type Frame =
  | { readonly type: "snapshot" | "update"; readonly version: number; readonly meta: FrameMeta; readonly sections: ReadonlyMap<string, Section> }
  | { readonly type: "error"; readonly version: number; readonly meta: ErrorMeta; readonly sections: ReadonlyMap<string, Section> };

/** Bytes that are not a valid protocol frame; the message says what is wrong. */
export class FrameError extends Error {
  override name = "FrameError";
}

const decoder = new TextDecoder("utf-8", { fatal: true });

function view(buffer: ArrayBuffer, dtype: DType, byteOffset: number, length: number): TypedArray {
  switch (dtype) {
    case "f32":
      return new Float32Array(buffer, byteOffset, length);
    case "f64":
      return new Float64Array(buffer, byteOffset, length);
    case "i32":
      return new Int32Array(buffer, byteOffset, length);
    case "u8":
      return new Uint8Array(buffer, byteOffset, length);
  }
}

/**
 * Parse one frame. `buffer` must be the frame alone, starting at byte 0 of the ArrayBuffer
 * (as a WebSocket with `binaryType = "arraybuffer"` delivers it), so sections can be viewed
 * in place. Throws FrameError for anything malformed, a session state this dashboard does not
 * know included (its buttons would not know what to offer), and a finish reason that is not
 * text (a reason it does not know is shown as it comes).
 */
export function decodeFrame(buffer: ArrayBuffer): Frame {
  if (buffer.byteLength < HEADER_BYTES) {
    throw new FrameError(
      `frame is ${buffer.byteLength} bytes, shorter than the ${HEADER_BYTES}-byte header`,
    );
  }
  const header = new DataView(buffer, 0, HEADER_BYTES);
  const magic = String.fromCharCode(
    header.getUint8(0),
    header.getUint8(1),
    header.getUint8(2),
    header.getUint8(3),
  );
  if (magic !== MAGIC) {
    throw new FrameError(`bad magic ${JSON.stringify(magic)}, expected "${MAGIC}"`);
  }
  const version = header.getUint8(4);
  if (version !== PROTOCOL_VERSION) {
    throw new FrameError(`protocol version ${version}, this dashboard knows ${PROTOCOL_VERSION}`);
  }
  const typeCode = header.getUint8(5);
  const type = FRAME_TYPES[typeCode];
  if (type === undefined) {
    throw new FrameError(`unknown frame type ${typeCode}`);
  }
  const metaLength = header.getUint32(8, true);
  const binaryOffset = header.getUint32(12, true);
  if (
    binaryOffset % ALIGN !== 0 ||
    binaryOffset < HEADER_BYTES + metaLength ||
    binaryOffset > buffer.byteLength
  ) {
    throw new FrameError(`bad binary offset ${binaryOffset}`);
  }
  let meta: unknown;
  try {
    meta = JSON.parse(decoder.decode(new Uint8Array(buffer, HEADER_BYTES, metaLength)));
  } catch (error) {
    throw new FrameError(`the metadata is not UTF-8 JSON (${(error as Error).message})`);
  }
  if (typeof meta !== "object" || meta === null || Array.isArray(meta)) {
    throw new FrameError("the metadata is not a JSON object");
  }
  const entries = (meta as { sections?: unknown }).sections ?? [];
  if (!Array.isArray(entries)) {
    throw new FrameError("the metadata's sections is not a list");
  }
  const sections = new Map<string, Section>();
  for (const raw of entries as SectionEntry[]) {
    const itemBytes = ITEM_BYTES[raw.dtype];
    if (itemBytes === undefined) {
      throw new FrameError(`section ${JSON.stringify(raw.name)} has unknown dtype ${JSON.stringify(raw.dtype)}`);
    }
    const start = binaryOffset + Number(raw.offset);
    const nbytes = Number(raw.nbytes);
    const end = start + nbytes;
    if (start % ALIGN !== 0 || end > buffer.byteLength || nbytes < 0 || nbytes % itemBytes !== 0) {
      throw new FrameError(
        `section ${JSON.stringify(raw.name)} lies outside the frame or is misaligned`,
      );
    }
    const shape = raw.shape.map(Number);
    const count = shape.reduce((a, b) => a * b, 1);
    if (count * itemBytes !== nbytes) {
      throw new FrameError(
        `section ${JSON.stringify(raw.name)}: shape [${shape.join(", ")}] does not fit ${nbytes} bytes`,
      );
    }
    sections.set(raw.name, {
      name: raw.name,
      dtype: raw.dtype,
      shape,
      data: view(buffer, raw.dtype, start, count),
    });
  }
  if (type === "error") {
    return { type, version, meta: meta as ErrorMeta, sections };
  }
  const state = (meta as { state?: unknown }).state;
  if (!isSessionState(state)) {
    const found = state === undefined ? "no session state" : `unknown session state ${JSON.stringify(state)}`;
    throw new FrameError(`${found}, expected one of ${SESSION_STATES.join(", ")}`);
  }
  const stats = (meta as { stats?: { finish_reason?: unknown } | null }).stats;
  const reason = stats?.finish_reason;
  if (reason !== undefined && reason !== null && typeof reason !== "string") {
    throw new FrameError(`the finish reason ${JSON.stringify(reason)} is not text`);
  }
  return { type, version, meta: meta as FrameMeta, sections };
}

/** A section's data as the given typed array class, or null when absent or of another dtype. */
export function sectionOf<T extends TypedArray>(
  frame: Frame,
  name: string,
  kind: new (...args: never[]) => T,
): { data: T; shape: readonly number[] } | null {
  const section = frame.sections.get(name);
  if (section === undefined || !(section.data instanceof kind)) {
    return null;
  }
  return { data: section.data as T, shape: section.shape };
}
