/**
 * The drawing benchmark (`/?bench=1&seconds=3&particles=1000`): the real decoder, model and
 * renderer fed with synthetic frames — a 5 × 5 m map at 1 cm (500 × 500 cells in 64 × 64
 * tiles) and 1,000 particles — one update per animation frame, each moving the particles,
 * the scan and the robot and changing a few tiles, as a running session does. It counts the
 * frames drawn and how long each draw took; the result lands in `window.__ev3slamBench`
 * and in the page (`#bench-result`).
 */

import { SessionModel } from "./model";
import { decodeFrame } from "./protocol";
import { Renderer } from "./renderer";
import { browserSurfaces } from "./tile_cache";

type Array_ = Float32Array | Float64Array | Int32Array | Uint8Array;

const DTYPE_OF = (a: Array_): string =>
  a instanceof Float32Array ? "f32" : a instanceof Float64Array ? "f64" : a instanceof Int32Array ? "i32" : "u8";

/** Lay out a protocol v1 frame (as backend/service/frames.py's encode_frame does). */
export function encodeFrame(
  type: "snapshot" | "update",
  meta: Record<string, unknown>,
  sections: Record<string, { data: Array_; shape: number[] }>,
): ArrayBuffer {
  const pad = (n: number): number => Math.ceil(n / 8) * 8;
  const table: object[] = [];
  let offset = 0;
  for (const [name, { data, shape }] of Object.entries(sections)) {
    table.push({ name, dtype: DTYPE_OF(data), shape, offset, nbytes: data.byteLength });
    offset += pad(data.byteLength);
  }
  const json = new TextEncoder().encode(JSON.stringify({ ...meta, type, sections: table }));
  const binary = pad(16 + json.length);
  const buffer = new ArrayBuffer(binary + offset);
  const bytes = new Uint8Array(buffer);
  bytes.set([0x45, 0x56, 0x33, 0x46, 1, type === "snapshot" ? 1 : 2, 0, 0]);
  const dv = new DataView(buffer);
  dv.setUint32(8, json.length, true);
  dv.setUint32(12, binary, true);
  bytes.set(json, 16);
  let at = binary;
  for (const { data } of Object.values(sections)) {
    bytes.set(new Uint8Array(data.buffer, data.byteOffset, data.byteLength), at);
    at += pad(data.byteLength);
  }
  return buffer;
}

const RES = 0.01;
let TILE = 64;
let CELLS = 500; // 5 m at 1 cm

function mazeCell(col: number, row: number): number {
  const wall =
    col < 3 || row < 3 || col >= CELLS - 3 || row >= CELLS - 3 || (col % 100 < 3 && row % 160 > 40) || (row % 100 < 3 && col % 140 > 50);
  if (wall) return 254;
  if ((col * 7 + row * 13) % 97 === 0) return 255;
  return 0;
}

function tileCells(tx: number, ty: number, flip: number): Uint8Array {
  const cells = new Uint8Array(TILE * TILE);
  for (let r = 0; r < TILE; r += 1) {
    for (let c = 0; c < TILE; c += 1) {
      const col = tx * TILE + c;
      const row = CELLS - 1 - (ty * TILE + (TILE - 1 - r)); // rows-down inside the tile
      const inside = col < CELLS && row >= 0;
      let value = inside ? mazeCell(col, row) : 255;
      if (inside && flip && ((c + r + flip) % 23 === 0)) value = 128;
      cells[r * TILE + c] = value;
    }
  }
  return cells;
}

function frame(kind: "snapshot" | "update", seq: number, particles: number, tiles: [number, number][]): ArrayBuffer {
  const t = seq * 0.1;
  const x = 2.5 + 1.5 * Math.cos(t * 0.3);
  const y = 2.5 + 1.5 * Math.sin(t * 0.3);
  const theta = t * 0.3 + Math.PI / 2;
  const p = new Float32Array(particles * 4);
  for (let i = 0; i < particles; i += 1) {
    const a = i * 2.399963 + t;
    const r = 0.4 * Math.sqrt(i / particles);
    p[4 * i] = x + r * Math.cos(a);
    p[4 * i + 1] = y + r * Math.sin(a);
    p[4 * i + 2] = theta;
    p[4 * i + 3] = (1 + ((i * 31) % 17)) / (9 * particles);
  }
  const scan = new Float32Array(36 * 2);
  for (let b = 0; b < 36; b += 1) {
    const a = theta + (b * Math.PI) / 18;
    const range = b % 5 === 0 ? NaN : 0.3 + 0.3 * Math.abs(Math.sin(b + t));
    scan[2 * b] = x + range * Math.cos(a);
    scan[2 * b + 1] = y + range * Math.sin(a);
  }
  const xy = new Int32Array(tiles.flat());
  const cells = new Uint8Array(tiles.length * TILE * TILE);
  tiles.forEach(([tx, ty], i) => cells.set(tileCells(tx, ty, seq % 7), i * TILE * TILE));
  const trajectory = new Float64Array([t, x, y, theta]);
  return encodeFrame(
    kind,
    {
      protocol: 1, session: "bench", seq, epoch: 0, state: "running",
      stats: { steps: seq + 1, scans_per_s: 60, effective_sample_size: particles / 2, particles },
      step: seq, t, pose: [x, y, theta], mean_pose: [x, y, theta], truth: [x + 0.01, y, theta],
      trajectory_from: seq, trajectory_length: seq + 1,
      tile: { size: TILE, resolution_m: RES, level: 0 }, world: null,
    },
    {
      particles: { data: p, shape: [particles, 4] },
      scan: { data: scan, shape: [36, 2] },
      trajectory: { data: trajectory, shape: [1, 4] },
      tile_xy: { data: xy, shape: [tiles.length, 2] },
      tile_cells: { data: cells, shape: [tiles.length, TILE, TILE] },
    },
  );
}

export async function runBench(): Promise<void> {
  const params = new URLSearchParams(window.location.search);
  const seconds = Number(params.get("seconds") ?? 3);
  const particles = Number(params.get("particles") ?? 1000);
  CELLS = Number(params.get("cells") ?? 500);
  TILE = Number(params.get("tile") ?? 64);
  const canvas = document.querySelector<HTMLCanvasElement>('[data-testid="map-canvas"]');
  if (canvas === null) throw new Error("no map canvas");
  document.getElementById("empty-note")?.remove();
  const model = new SessionModel(browserSurfaces);
  const renderer = new Renderer(canvas, model);
  const side = Math.ceil(CELLS / TILE);
  const all: [number, number][] = [];
  for (let ty = 0; ty < side; ty += 1) for (let tx = 0; tx < side; tx += 1) all.push([tx, ty]);
  const snapshot = frame("snapshot", 0, particles, all);
  const applyStarted = performance.now();
  model.apply(decodeFrame(snapshot));
  const snapshotApplyMs = performance.now() - applyStarted;
  renderer.fit();
  // the first snapshot's tiles are painted within a budget per frame: time until all are
  const paintStarted = performance.now();
  let firstFrames = 0;
  while (model.tiles.stale > 0 && firstFrames < 10_000) {
    renderer.draw();
    firstFrames += 1;
    await new Promise((resolve) => window.requestAnimationFrame(resolve));
  }
  const snapshotPaintMs = performance.now() - paintStarted;
  const draws: number[] = [];
  renderer.onDrawn = () => draws.push(renderer.lastDrawMs);
  renderer.start();
  let seq = 1;
  let fed = 0;
  const started = performance.now();
  const drawnBefore = renderer.framesDrawn;
  await new Promise<void>((resolve) => {
    const feed = (): void => {
      if (performance.now() - started >= seconds * 1000) {
        resolve();
        return;
      }
      const changed = [0, 1, 2].map((k) => all[(seq * 3 + k) % all.length] as [number, number]);
      model.apply(decodeFrame(frame("update", seq, particles, changed)));
      seq += 1;
      fed += 1;
      window.requestAnimationFrame(feed);
    };
    window.requestAnimationFrame(feed);
  });
  const elapsed = (performance.now() - started) / 1000;
  renderer.stop();
  const frames = renderer.framesDrawn - drawnBefore;
  const sorted = [...draws].sort((a, b) => a - b);
  const pick = (q: number): number => sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))] ?? 0;
  const result = {
    seconds: elapsed,
    framesFed: fed,
    framesDrawn: frames,
    fps: frames / elapsed,
    drawMsMedian: pick(0.5),
    drawMsP95: pick(0.95),
    particles,
    tiles: model.tiles.size,
    snapshotBytes: snapshot.byteLength,
    snapshotApplyMs,
    snapshotPaintMs,
    snapshotPaintFrames: firstFrames,
    tileSize: TILE,
    cells: CELLS * CELLS,
    canvas: [canvas.width, canvas.height],
  };
  window.__ev3slamBench = result;
  const out = document.createElement("pre");
  out.id = "bench-result";
  out.textContent = JSON.stringify(result);
  document.body.append(out);
}
