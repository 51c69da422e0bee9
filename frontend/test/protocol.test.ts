/**
 * The frame decoder against frames built byte by byte to the layout of docs/protocol.md
 * (magic, version, type, reserved, M, B, JSON metadata, zero padding, aligned sections).
 */

import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { decodeFrame, FrameError, sectionOf } from "../src/protocol";
import { SESSION_STATES } from "../src/session_state";

interface RawSection {
  name: string;
  dtype: string;
  shape: number[];
  bytes: Uint8Array;
}

function le32(value: number): number[] {
  return [value & 0xff, (value >>> 8) & 0xff, (value >>> 16) & 0xff, (value >>> 24) & 0xff];
}

function bytesOf(array: Float32Array | Float64Array | Int32Array | Uint8Array): Uint8Array {
  return new Uint8Array(array.buffer, array.byteOffset, array.byteLength);
}

/** A frame assembled by hand; `patch` may change bytes afterwards to make it invalid. */
function buildFrame(
  typeCode: number,
  meta: Record<string, unknown>,
  sections: RawSection[],
  options: { version?: number; magic?: string } = {},
): ArrayBuffer {
  const table: object[] = [];
  const blobs: number[] = [];
  for (const section of sections) {
    table.push({
      name: section.name,
      dtype: section.dtype,
      shape: section.shape,
      offset: blobs.length,
      nbytes: section.bytes.length,
    });
    blobs.push(...section.bytes);
    while (blobs.length % 8 !== 0) blobs.push(0);
  }
  const json = [...new TextEncoder().encode(JSON.stringify({ ...meta, sections: table }))];
  const header = [
    ...[...(options.magic ?? "EV3F")].map((c) => c.charCodeAt(0)),
    options.version ?? 1,
    typeCode,
    0,
    0,
    ...le32(json.length),
  ];
  let binaryOffset = 16 + json.length;
  while (binaryOffset % 8 !== 0) binaryOffset += 1;
  const all = [...header, ...le32(binaryOffset), ...json];
  while (all.length < binaryOffset) all.push(0);
  all.push(...blobs);
  return new Uint8Array(all).buffer;
}

const META = {
  type: "update",
  protocol: 1,
  session: "abc",
  seq: 7,
  epoch: 2,
  state: "running",
  stats: { steps: 12, coverage: null },
  step: 11,
  t: 3.5,
  pose: [0.1, 0.2, 0.3],
  mean_pose: [0.1, 0.2, 0.3],
  truth: null,
  trajectory_from: 11,
  trajectory_length: 12,
  tile: { size: 2, resolution_m: 0.01, level: 0 },
};

describe("decodeFrame", () => {
  test("reads the header, the metadata and every section by name", () => {
    const particles = new Float32Array([1, 2, 0.5, 0.25, -1, -2, -0.5, 0.75]);
    const trajectory = new Float64Array([3.5, 0.1, 0.2, 0.3]);
    const tileXy = new Int32Array([-1, 4]);
    const cells = new Uint8Array([0, 254, 255, 127]);
    const buffer = buildFrame(2, { ...META, "é": "ü" }, [
      { name: "tile_cells", dtype: "u8", shape: [1, 2, 2], bytes: cells }, // odd size first: padding
      { name: "particles", dtype: "f32", shape: [2, 4], bytes: bytesOf(particles) },
      { name: "trajectory", dtype: "f64", shape: [1, 4], bytes: bytesOf(trajectory) },
      { name: "tile_xy", dtype: "i32", shape: [1, 2], bytes: bytesOf(tileXy) },
      { name: "something_new", dtype: "u8", shape: [3], bytes: new Uint8Array([9, 9, 9]) },
    ]);
    const frame = decodeFrame(buffer);
    assert.equal(frame.version, 1);
    if (frame.type !== "update") throw new Error(`an update frame, not ${frame.type}`);
    assert.equal(frame.meta.seq, 7);
    assert.equal(frame.meta.epoch, 2);
    assert.deepEqual(frame.meta.pose, [0.1, 0.2, 0.3]);
    assert.equal((frame.meta as unknown as Record<string, unknown>)["é"], "ü");
    assert.deepEqual([...(sectionOf(frame, "particles", Float32Array)?.data ?? [])], [...particles]);
    assert.deepEqual(sectionOf(frame, "particles", Float32Array)?.shape, [2, 4]);
    assert.deepEqual([...(sectionOf(frame, "trajectory", Float64Array)?.data ?? [])], [...trajectory]);
    assert.deepEqual([...(sectionOf(frame, "tile_xy", Int32Array)?.data ?? [])], [-1, 4]);
    assert.deepEqual([...(sectionOf(frame, "tile_cells", Uint8Array)?.data ?? [])], [0, 254, 255, 127]);
    assert.equal(frame.sections.get("something_new")?.data.length, 3); // unknown names are kept
    assert.equal(sectionOf(frame, "scan", Float32Array), null); // absent
    assert.equal(sectionOf(frame, "particles", Float64Array), null); // other dtype
  });

  test("sections are views into the frame's buffer, not copies", () => {
    const buffer = buildFrame(1, { ...META, type: "snapshot" }, [
      { name: "scan", dtype: "f32", shape: [1, 2], bytes: bytesOf(new Float32Array([NaN, 1])) },
    ]);
    const frame = decodeFrame(buffer);
    const scan = frame.sections.get("scan");
    assert.equal(frame.type, "snapshot");
    assert.equal(scan?.data.buffer, buffer);
    assert.ok(Number.isNaN(scan?.data[0]));
  });

  test("an empty section (no tiles yet) is fine", () => {
    const frame = decodeFrame(
      buildFrame(1, { ...META, type: "snapshot" }, [
        { name: "tile_xy", dtype: "i32", shape: [0, 2], bytes: new Uint8Array(0) },
        { name: "tile_cells", dtype: "u8", shape: [0, 32, 32], bytes: new Uint8Array(0) },
      ]),
    );
    assert.equal(frame.sections.get("tile_cells")?.data.length, 0);
  });

  test("every session state is read as itself", () => {
    for (const state of SESSION_STATES) {
      const frame = decodeFrame(buildFrame(2, { ...META, state }, []));
      if (frame.type !== "update") throw new Error(`an update frame, not ${frame.type}`);
      assert.equal(frame.meta.state, state);
    }
  });

  test("a finished session's stats say why it finished; before that, or from an older server, nothing", () => {
    for (const reason of ["explored", "step limit", "stopped", "end of log", "a reason to come"]) {
      const stats = { steps: 40, finish_reason: reason };
      const frame = decodeFrame(buildFrame(2, { ...META, state: "finished", stats }, []));
      if (frame.type !== "update") throw new Error(`an update frame, not ${frame.type}`);
      assert.equal(frame.meta.stats.finish_reason, reason);
    }
    const running = decodeFrame(buildFrame(2, { ...META, stats: { steps: 3, finish_reason: null } }, []));
    if (running.type !== "update") throw new Error(`an update frame, not ${running.type}`);
    assert.equal(running.meta.stats.finish_reason, null);
    const older = decodeFrame(buildFrame(2, META, []));
    if (older.type !== "update") throw new Error(`an update frame, not ${older.type}`);
    assert.equal(older.meta.stats.finish_reason, undefined);
  });

  test("an error frame has its detail", () => {
    const frame = decodeFrame(buildFrame(3, { type: "error", protocol: 1, detail: "no such session", status: 404 }, []));
    assert.equal(frame.type, "error");
    if (frame.type !== "error") throw new Error("expected an error frame");
    assert.equal(frame.meta.detail, "no such session");
    assert.equal(frame.meta.status, 404);
    assert.equal(frame.sections.size, 0);
  });

  const invalid: [string, () => ArrayBuffer, RegExp][] = [
    ["shorter than the header", () => new Uint8Array([0x45, 0x56, 0x33]).buffer, /shorter than the 16-byte header/],
    ["a bad magic", () => buildFrame(2, META, [], { magic: "EV3X" }), /bad magic/],
    ["another protocol version", () => buildFrame(2, META, [], { version: 2 }), /protocol version 2/],
    ["an unknown frame type", () => buildFrame(9, META, []), /unknown frame type 9/],
    [
      "a misaligned binary offset",
      () => {
        const buffer = buildFrame(2, META, []);
        new DataView(buffer).setUint32(12, 17, true);
        return buffer;
      },
      /bad binary offset 17/,
    ],
    [
      "a binary offset inside the metadata",
      () => {
        const buffer = buildFrame(2, META, []);
        new DataView(buffer).setUint32(12, 8, true);
        return buffer;
      },
      /bad binary offset 8/,
    ],
    [
      "a section past the end",
      () => {
        const buffer = buildFrame(2, META, [
          { name: "scan", dtype: "f32", shape: [1, 2], bytes: bytesOf(new Float32Array([1, 2])) },
        ]);
        return buffer.slice(0, buffer.byteLength - 8);
      },
      /lies outside the frame/,
    ],
    [
      "a shape that does not fit the bytes",
      () =>
        buildFrame(2, META, [
          { name: "scan", dtype: "f32", shape: [3, 2], bytes: bytesOf(new Float32Array([1, 2])) },
        ]),
      /does not fit 8 bytes/,
    ],
    [
      "a finish reason that is not text",
      () => buildFrame(2, { ...META, state: "finished", stats: { finish_reason: 3 } }, []),
      /finish reason 3 is not text/,
    ],
    [
      "an unknown dtype",
      () => buildFrame(2, META, [{ name: "x", dtype: "f16", shape: [1], bytes: new Uint8Array(2) }]),
      /unknown dtype/,
    ],
    [
      "metadata that is not JSON",
      () => {
        const buffer = buildFrame(2, META, []);
        new Uint8Array(buffer)[16] = 0x7b + 1; // "|" instead of "{"
        return buffer;
      },
      /not UTF-8 JSON/,
    ],
    ["an unknown session state", () => buildFrame(2, { ...META, state: "sleeping" }, []), /unknown session state "sleeping"/],
    [
      "a snapshot without a session state",
      () => buildFrame(1, { ...META, type: "snapshot", state: undefined }, []),
      /no session state, expected one of created, running/,
    ],
  ];
  for (const [what, make, message] of invalid) {
    test(`rejects ${what}`, () => {
      assert.throws(() => decodeFrame(make()), (error: unknown) => error instanceof FrameError && message.test(error.message));
    });
  }
});
