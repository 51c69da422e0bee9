/**
 * The pure part of the world upload (worlds.ts draws and wires it): ROS map_server's rule that
 * turns grey levels into the simulator's walls (backend/sim/world.py, ImageRule), the test for an
 * image that looks inverted, a strict reader of map_server's flat YAML to fill the form in, a PGM
 * decoder (browsers decode PNG and JPG, not PGM, the usual format of a ROS map), and the words and
 * sizes of the preview.
 */

/** How grey levels become walls: occupancy p = (255 − v) / 255, or v / 255 with `negate`. */
export interface ImageRule {
  negate: boolean;
  occupiedThresh: number;
  freeThresh: number;
}

export const DEFAULT_RULE: Readonly<ImageRule> = { negate: false, occupiedThresh: 0.65, freeThresh: 0.196 };

/**
 * The three classes of map_server's trinary mode. The simulator's floor is FREE only: UNKNOWN and
 * OCCUPIED are both wall (the preview shades them apart, so that occupied_thresh shows).
 */
export const FREE = 0;
export const UNKNOWN = 1;
export const OCCUPIED = 2;
export type PixelClass = typeof FREE | typeof UNKNOWN | typeof OCCUPIED;

/** The preview's colours per class (RGB). */
export const CLASS_COLOURS: Readonly<Record<PixelClass, readonly [number, number, number]>> = {
  [FREE]: [255, 255, 255],
  [UNKNOWN]: [92, 104, 122],
  [OCCUPIED]: [17, 24, 39],
};

/** A pixel's grey level as Pillow's convert("L") computes it (ITU-R 601-2 luma), as the server does. */
export function greyOf(r: number, g: number, b: number): number {
  return (r * 19595 + g * 38470 + b * 7471 + 0x8000) >> 16;
}

/**
 * One pixel's class: grey level `grey` (0..255) with opacity `alpha` (0..255). The occupancy is
 * scaled by the opacity, so transparent pixels are floor; the comparisons are the server's
 * (`_walls` in backend/sim/world.py), in the same arithmetic.
 */
export function classify(grey: number, alpha: number, rule: ImageRule): PixelClass {
  const darkness = rule.negate ? grey : 255 - grey;
  if (alpha >= 255) {
    if (darkness < rule.freeThresh * 255) return FREE;
    return darkness > rule.occupiedThresh * 255 ? OCCUPIED : UNKNOWN;
  }
  const scaled = darkness * alpha; // p · 255²
  if (scaled < rule.freeThresh * 65025) return FREE;
  return scaled > rule.occupiedThresh * 65025 ? OCCUPIED : UNKNOWN;
}

export interface Binarised {
  width: number;
  height: number;
  /** One PixelClass per pixel, rows down. */
  classes: Uint8Array;
  free: number;
  unknown: number;
  occupied: number;
}

/** The classes of RGBA pixels (as a canvas's getImageData gives them: not premultiplied). */
export function binarise(rgba: ArrayLike<number>, width: number, height: number, rule: ImageRule): Binarised {
  const count = width * height;
  if (rgba.length < count * 4) throw new Error(`binarise: ${rgba.length} bytes for ${width} × ${height} pixels`);
  const classes = new Uint8Array(count);
  const tally = [0, 0, 0];
  // 256 × 2 look-ups for the opaque pixels, the usual case; the rest go through classify.
  const opaque = new Uint8Array(256);
  for (let v = 0; v < 256; v += 1) opaque[v] = classify(v, 255, rule);
  for (let i = 0; i < count; i += 1) {
    const o = i * 4;
    const grey = greyOf(rgba[o] ?? 0, rgba[o + 1] ?? 0, rgba[o + 2] ?? 0);
    const alpha = rgba[o + 3] ?? 255;
    const kind = alpha >= 255 ? (opaque[grey] ?? FREE) : classify(grey, alpha, rule);
    classes[i] = kind;
    tally[kind] = (tally[kind] ?? 0) + 1;
  }
  return { width, height, classes, free: tally[FREE] ?? 0, unknown: tally[UNKNOWN] ?? 0, occupied: tally[OCCUPIED] ?? 0 };
}

/** Paint classes into RGBA pixels (e.g. an ImageData's `data`) in CLASS_COLOURS, opaque. */
export function paintClasses(binarised: Binarised, out: Uint8ClampedArray): void {
  const { classes } = binarised;
  for (let i = 0; i < classes.length; i += 1) {
    const [r, g, b] = CLASS_COLOURS[(classes[i] ?? FREE) as PixelClass];
    const o = i * 4;
    out[o] = r;
    out[o + 1] = g;
    out[o + 2] = b;
    out[o + 3] = 255;
  }
}

/** The share of floor (FREE) pixels, 0..1. */
export function freeShare(binarised: Binarised): number {
  const total = binarised.width * binarised.height;
  return total === 0 ? 0 : binarised.free / total;
}

/**
 * Whether an image looks inverted under `rule`: little floor (under 35 %) where reading it the other
 * way round (negate flipped) gives mostly floor, and at least twice as much. That is a maze drawn in
 * white on black: its dark floor and dark border come out as wall, its thin light walls as the only
 * floor. (The border alone tells nothing: a maze's outer wall is dark either way round.) A dark or
 * grey photo, whose floor inverting does not give, is not inverted.
 */
export function looksInverted(rgba: ArrayLike<number>, width: number, height: number, rule: ImageRule): boolean {
  const now = freeShare(binarise(rgba, width, height, rule));
  if (now >= 0.35) return false;
  const flipped = freeShare(binarise(rgba, width, height, { ...rule, negate: !rule.negate }));
  return flipped >= 0.5 && flipped >= 2 * now;
}

/** The server's refusal of a rule, in the same words; null when it is fine. */
export function checkRule(rule: ImageRule): string | null {
  for (const [name, value, fallback] of [
    ["occupied_thresh", rule.occupiedThresh, DEFAULT_RULE.occupiedThresh],
    ["free_thresh", rule.freeThresh, DEFAULT_RULE.freeThresh],
  ] as const) {
    if (!Number.isFinite(value) || value < 0 || value > 1) {
      return `${name} must be a probability between 0 and 1 (map_server's default: ${fallback}), got ${value}`;
    }
  }
  if (rule.freeThresh >= rule.occupiedThresh) {
    return `free_thresh ${rule.freeThresh} is not below occupied_thresh ${rule.occupiedThresh} — free_thresh must be the smaller one (map_server's defaults: 0.196 and 0.65)`;
  }
  return null;
}

// ------------------------------------------------------------------------------ map_server YAML

/** What a map_server YAML says (plus our `start`), as far as the form shows it. */
export interface MapYamlFields {
  image?: string;
  resolution?: number;
  origin?: [number, number, number];
  negate?: boolean;
  occupiedThresh?: number;
  freeThresh?: number;
  mode?: string;
  start?: [number, number, number];
}

export interface ParsedMapYaml {
  fields: MapYamlFields;
  /** What could not be read, one sentence each ("line 3: …"); the server has the last word. */
  problems: string[];
}

type Scalar = string | number | boolean | null;
type Value = Scalar | Scalar[];

/** YAML 1.1 plain scalars as PyYAML's safe_load reads them (the server's), as far as a world YAML needs. */
function scalar(text: string): Scalar {
  const t = text.trim();
  if (t === "" || t === "~" || /^null$/i.test(t)) return null;
  if (/^(true|yes|on)$/i.test(t)) return true;
  if (/^(false|no|off)$/i.test(t)) return false;
  const quoted = /^(["'])(.*)\1$/.exec(t);
  if (quoted) return quoted[2] ?? "";
  // PyYAML's YAML 1.1 numbers: a float has a dot and a signed exponent (1e-2 is a string there)
  if (/^[-+]?(0|[1-9][0-9_]*)$/.test(t) || /^([-+]?[0-9][0-9_]*)?\.[0-9_]*([eE][-+][0-9]+)?$/.test(t)) {
    const n = Number(t.replace(/_/g, ""));
    if (Number.isFinite(n)) return n;
  }
  return t;
}

/** Cut a `#` comment that starts a line or follows a blank, outside quotes. */
function withoutComment(line: string): string {
  let quote: string | null = null;
  for (let i = 0; i < line.length; i += 1) {
    const c = line[i];
    if (quote !== null) {
      if (c === quote) quote = null;
    } else if (c === '"' || c === "'") {
      quote = c;
    } else if (c === "#" && (i === 0 || /\s/.test(line[i - 1] ?? ""))) {
      return line.slice(0, i);
    }
  }
  return line;
}

function value(text: string): Value | undefined {
  const t = text.trim();
  if (t.startsWith("[")) {
    if (!t.endsWith("]")) return undefined;
    const inner = t.slice(1, -1).trim();
    return inner === "" ? [] : inner.split(",").map(scalar);
  }
  if (t.startsWith("{") || t.startsWith("|") || t.startsWith(">") || t.startsWith("&") || t.startsWith("*")) {
    return undefined;
  }
  return scalar(t);
}

function numbers(v: Value, length: number): number[] | null {
  if (!Array.isArray(v) || v.length !== length) return null;
  const out: number[] = [];
  for (const item of v) {
    if (typeof item !== "number" || !Number.isFinite(item)) return null;
    out.push(item);
  }
  return out;
}

/**
 * Read a map_server YAML: flat `key: value` lines, numbers, quoted or plain strings and flow
 * lists `[x, y, yaw]`, `#` comments. Anything else (nesting, anchors, block scalars) is a problem
 * line, and so is a field of the wrong kind; unknown keys are skipped, like map_server does.
 */
export function parseMapYaml(text: string): ParsedMapYaml {
  const fields: MapYamlFields = {};
  const problems: string[] = [];
  const lines = text.replace(/^\uFEFF/, "").split(/\r?\n/);
  lines.forEach((raw, index) => {
    const where = `line ${index + 1}`;
    const line = withoutComment(raw);
    if (line.trim() === "" || line.trim() === "---" || line.trim() === "...") return;
    if (/^\s/.test(line)) {
      problems.push(`${where}: indented; a map_server YAML is flat key: value lines`);
      return;
    }
    const match = /^([A-Za-z_][\w-]*)\s*:(?:\s+(.*))?$/.exec(line.trimEnd());
    if (match === null) {
      problems.push(`${where}: not key: value`);
      return;
    }
    const key = match[1] ?? "";
    const v = value(match[2] ?? "");
    if (v === undefined) {
      problems.push(`${where}: ${key} has a value this form cannot read`);
      return;
    }
    const wrong = (what: string): void => {
      problems.push(`${where}: ${key} should be ${what}`);
    };
    switch (key) {
      case "image":
        if (typeof v === "string") fields.image = v;
        else wrong("a file name");
        break;
      case "resolution":
        if (typeof v === "number" && v > 0) fields.resolution = v;
        else wrong("a positive number of metres per pixel");
        break;
      case "origin": {
        const xyz = numbers(v, 3);
        if (xyz) fields.origin = [xyz[0] ?? 0, xyz[1] ?? 0, xyz[2] ?? 0];
        else wrong("[x, y, yaw]");
        break;
      }
      case "start": {
        const xyt = numbers(v, 3);
        if (xyt) fields.start = [xyt[0] ?? 0, xyt[1] ?? 0, xyt[2] ?? 0];
        else wrong("[x, y, theta]");
        break;
      }
      case "negate":
        if (v === 0 || v === 1 || typeof v === "boolean") fields.negate = v === 1 || v === true;
        else wrong("0 or 1");
        break;
      case "occupied_thresh":
      case "free_thresh":
        if (typeof v === "number" && v >= 0 && v <= 1) {
          if (key === "occupied_thresh") fields.occupiedThresh = v;
          else fields.freeThresh = v;
        } else {
          wrong("a number between 0 and 1");
        }
        break;
      case "mode":
        if (v === "trinary" || v === "scale") fields.mode = v;
        else wrong("trinary or scale (raw has no walls)");
        break;
      default:
        break; // map_server skips what it does not know; so do we
    }
  });
  return { fields, problems };
}

/** A YAML file by its name or type (the image input takes it too, and hands it over). */
export function isYamlFile(name: string, type = ""): boolean {
  return /\.ya?ml$/i.test(name) || /(^|[/+-])yaml$/i.test(type);
}

/** The file name at the end of a path such as a YAML's `image: maps/office.pgm`. */
export function baseName(path: string): string {
  return path.split(/[\\/]/).pop() ?? path;
}

// --------------------------------------------------------------------------------------- PGM

export interface GreyImage {
  width: number;
  height: number;
  /** 0..255 per pixel, rows down. */
  grey: Uint8Array;
}

/** True for the magic of a PGM (P5 binary, P2 plain). */
export function isPgm(bytes: Uint8Array): boolean {
  return bytes.length > 2 && bytes[0] === 0x50 && (bytes[1] === 0x35 || bytes[1] === 0x32) && /\s/.test(String.fromCharCode(bytes[2] ?? 0));
}

/**
 * Decode a PGM (P5 with 8- or 16-bit samples, or plain P2) to grey levels 0..255 as the server
 * reads it (16-bit samples ÷ 257, other maxvals scaled); null if it is not a PGM it can read.
 */
export function decodePgm(bytes: Uint8Array): GreyImage | null {
  if (!isPgm(bytes)) return null;
  const plain = bytes[1] === 0x32;
  let pos = 2;
  const token = (): number | null => {
    for (;;) {
      while (pos < bytes.length && /\s/.test(String.fromCharCode(bytes[pos] ?? 0))) pos += 1;
      if (bytes[pos] !== 0x23) break; // '#': a comment to the end of the line
      while (pos < bytes.length && bytes[pos] !== 0x0a && bytes[pos] !== 0x0d) pos += 1;
    }
    const start = pos;
    while (pos < bytes.length && bytes[pos]! >= 0x30 && bytes[pos]! <= 0x39) pos += 1;
    if (pos === start) return null;
    return Number(String.fromCharCode(...bytes.subarray(start, pos)));
  };
  const width = token();
  const height = token();
  const maxval = token();
  if (width === null || height === null || maxval === null) return null;
  if (width < 1 || height < 1 || maxval < 1 || maxval > 65535 || width * height > 4096 * 4096) return null;
  const count = width * height;
  const grey = new Uint8Array(count);
  const scale = (v: number): number =>
    maxval === 255 ? v : maxval === 65535 ? Math.floor(v / 257) : Math.min(255, Math.round((v * 255) / maxval));
  if (plain) {
    for (let i = 0; i < count; i += 1) {
      const v = token();
      if (v === null) return null;
      grey[i] = scale(v);
    }
    return { width, height, grey };
  }
  pos += 1; // the one whitespace byte after maxval
  const wide = maxval > 255;
  if (bytes.length - pos < count * (wide ? 2 : 1)) return null;
  for (let i = 0; i < count; i += 1) {
    const v = wide ? (bytes[pos + 2 * i]! << 8) | bytes[pos + 2 * i + 1]! : bytes[pos + i]!;
    grey[i] = scale(v);
  }
  return { width, height, grey };
}

/** Grey levels as opaque RGBA pixels (for an ImageData). */
export function greyToRgba(image: GreyImage): Uint8ClampedArray {
  const out = new Uint8ClampedArray(image.width * image.height * 4);
  image.grey.forEach((v, i) => {
    out[i * 4] = v;
    out[i * 4 + 1] = v;
    out[i * 4 + 2] = v;
    out[i * 4 + 3] = 255;
  });
  return out;
}

// ------------------------------------------------------------------------------- the preview

/**
 * Where the binarised copy is computed: at most one pixel per device pixel of the preview (a
 * 3000 px image is reduced first, smoothly, then thresholded: no aliasing), never larger than the
 * image (a small image is thresholded pixel for pixel, then drawn scaled up without smoothing).
 */
export function workingSize(
  imageWidth: number,
  imageHeight: number,
  cssWidth: number,
  devicePixelRatio: number,
): { width: number; height: number } {
  const width = Math.max(1, Math.min(imageWidth, Math.round(cssWidth * devicePixelRatio)));
  return { width, height: Math.max(1, Math.round((imageHeight * width) / imageWidth)) };
}

/** A preview point (CSS px, image scaled by `scale`) → world metres, the image placed at `origin`. */
export function previewToWorldAt(
  px: number,
  py: number,
  scale: number,
  imageHeightPx: number,
  resolutionM: number,
  origin: readonly [number, number] = [0, 0],
): { x: number; y: number } {
  return { x: origin[0] + (px / scale) * resolutionM, y: origin[1] + (imageHeightPx - py / scale) * resolutionM };
}

/** World metres → the preview point (the inverse of previewToWorldAt). */
export function worldToPreview(
  x: number,
  y: number,
  scale: number,
  imageHeightPx: number,
  resolutionM: number,
  origin: readonly [number, number] = [0, 0],
): { px: number; py: number } {
  return { px: ((x - origin[0]) / resolutionM) * scale, py: (imageHeightPx - (y - origin[1]) / resolutionM) * scale };
}

/** The preview's first words: the image's own size, in metres and pixels (never another image's). */
export function describeImage(widthPx: number, heightPx: number, resolutionM: number): string {
  return `${(widthPx * resolutionM).toFixed(2)} × ${(heightPx * resolutionM).toFixed(2)} m (${widthPx} × ${heightPx} px)`;
}

/** A note on the grey pixels the simulator takes as wall, when there are many (a photo); else null. */
export function greyNote(binarised: Binarised, rule: ImageRule): string | null {
  const total = binarised.width * binarised.height;
  const share = total === 0 ? 0 : binarised.unknown / total;
  if (share < 0.1) return null;
  return `${Math.round(share * 100)} % of the image is grey between the thresholds (shaded): the simulator takes it as wall. If that is floor, raise the free threshold (now ${rule.freeThresh}).`;
}
