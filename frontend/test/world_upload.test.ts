import assert from "node:assert/strict";
import { describe, test } from "node:test";

import {
  binarise,
  checkRule,
  classify,
  DEFAULT_RULE,
  decodePgm,
  describeImage,
  FREE,
  greyNote,
  greyOf,
  isYamlFile,
  looksInverted,
  OCCUPIED,
  paintClasses,
  parseMapYaml,
  previewToWorldAt,
  UNKNOWN,
  workingSize,
  worldToPreview,
} from "../src/world_upload";

/** Opaque grey pixels as RGBA. */
function rgbaOf(grey: number[]): Uint8ClampedArray {
  const out = new Uint8ClampedArray(grey.length * 4);
  grey.forEach((v, i) => out.set([v, v, v, 255], i * 4));
  return out;
}

/** A w × h room: a `wall` px border of `wallGrey`, the floor `floorGrey`. */
function room(w: number, h: number, wallGrey: number, floorGrey: number, wall = 2): Uint8ClampedArray {
  const grey: number[] = [];
  for (let y = 0; y < h; y += 1) {
    for (let x = 0; x < w; x += 1) {
      const edge = x < wall || y < wall || x >= w - wall || y >= h - wall;
      grey.push(edge ? wallGrey : floorGrey);
    }
  }
  return rgbaOf(grey);
}

describe("map_server's rule, as the simulator reads an image", () => {
  test("occupied above occupied_thresh, free below free_thresh, unknown between", () => {
    assert.equal(classify(255, 255, DEFAULT_RULE), FREE);
    assert.equal(classify(0, 255, DEFAULT_RULE), OCCUPIED);
    assert.equal(classify(128, 255, DEFAULT_RULE), UNKNOWN); // p 0.498
    assert.equal(classify(210, 255, DEFAULT_RULE), FREE); // p 0.176
    // map.pgm's unknown 205 (p 0.196) is not below 0.196: unknown, so wall
    assert.equal(classify(205, 255, DEFAULT_RULE), UNKNOWN);
    assert.equal(classify(254, 255, DEFAULT_RULE), FREE);
    assert.equal(classify(90, 255, DEFAULT_RULE), UNKNOWN); // p 0.647
    assert.equal(classify(89, 255, DEFAULT_RULE), OCCUPIED); // p 0.651
  });

  test("negate reads light pixels as walls", () => {
    const negate = { ...DEFAULT_RULE, negate: true };
    assert.equal(classify(255, 255, negate), OCCUPIED);
    assert.equal(classify(0, 255, negate), FREE);
    assert.equal(classify(128, 255, negate), UNKNOWN);
  });

  test("the thresholds move the line, and transparent pixels are floor", () => {
    assert.equal(classify(150, 255, DEFAULT_RULE), UNKNOWN);
    assert.equal(classify(150, 255, { ...DEFAULT_RULE, freeThresh: 0.5 }), FREE);
    assert.equal(classify(0, 0, DEFAULT_RULE), FREE);
    assert.equal(classify(0, 128, DEFAULT_RULE), UNKNOWN); // p = 1 · 128 / 255
  });

  test("grey levels as Pillow's convert('L')", () => {
    assert.equal(greyOf(255, 255, 255), 255);
    assert.equal(greyOf(0, 0, 0), 0);
    assert.equal(greyOf(255, 255, 0), 226); // yellow is light: floor
    assert.equal(greyOf(0, 0, 90), 10);
  });

  test("binarise counts the classes and paints them", () => {
    const b = binarise(rgbaOf([0, 128, 255, 255]), 2, 2, DEFAULT_RULE);
    assert.deepEqual(Array.from(b.classes), [OCCUPIED, UNKNOWN, FREE, FREE]);
    assert.deepEqual([b.free, b.unknown, b.occupied], [2, 1, 1]);
    const out = new Uint8ClampedArray(16);
    paintClasses(b, out);
    assert.deepEqual(Array.from(out.slice(8, 12)), [255, 255, 255, 255]);
    assert.ok((out[0] ?? 255) < 50 && (out[4] ?? 255) < 128 && (out[4] ?? 0) > (out[0] ?? 0));
    assert.throws(() => binarise(new Uint8ClampedArray(4), 2, 2, DEFAULT_RULE), /bytes/);
  });

  test("checkRule refuses what the server refuses, naming the field", () => {
    assert.equal(checkRule(DEFAULT_RULE), null);
    assert.match(checkRule({ ...DEFAULT_RULE, occupiedThresh: 1.5 }) ?? "", /^occupied_thresh must be a probability/);
    assert.match(checkRule({ ...DEFAULT_RULE, freeThresh: Number.NaN }) ?? "", /^free_thresh must be/);
    assert.match(checkRule({ ...DEFAULT_RULE, freeThresh: 0.65 }) ?? "", /free_thresh 0.65 is not below occupied_thresh 0.65/);
  });
});

describe("an image that looks inverted", () => {
  test("white walls on black look inverted; the same maze with negate does not", () => {
    const inverted = room(40, 30, 255, 0);
    assert.equal(looksInverted(inverted, 40, 30, DEFAULT_RULE), true);
    assert.equal(looksInverted(inverted, 40, 30, { ...DEFAULT_RULE, negate: true }), false);
  });

  test("black walls on white do not, unless read with negate", () => {
    const maze = room(40, 30, 0, 255);
    assert.equal(looksInverted(maze, 40, 30, DEFAULT_RULE), false);
    assert.equal(looksInverted(maze, 40, 30, { ...DEFAULT_RULE, negate: true }), true);
  });

  test("a dark or grey photo is not inverted: inverting gives no floor either", () => {
    assert.equal(looksInverted(room(40, 30, 20, 150), 40, 30, DEFAULT_RULE), false);
    assert.equal(looksInverted(rgbaOf(new Array(100).fill(40)), 10, 10, DEFAULT_RULE), true); // all dark: inverting gives floor
    assert.equal(looksInverted(rgbaOf(new Array(100).fill(128)), 10, 10, DEFAULT_RULE), false);
  });

  test("grey paper gets a note to raise the free threshold", () => {
    const photo = binarise(room(40, 30, 20, 170), 40, 30, DEFAULT_RULE);
    assert.match(greyNote(photo, DEFAULT_RULE) ?? "", /% of the image is grey .* raise the free threshold \(now 0.196\)/);
    assert.equal(greyNote(binarise(room(40, 30, 0, 255), 40, 30, DEFAULT_RULE), DEFAULT_RULE), null);
  });
});

describe("map_server YAML for the form", () => {
  test("reads the flat fields, comments and flow lists", () => {
    const { fields, problems } = parseMapYaml(
      [
        "# a ROS map",
        "image: maps/office.pgm   # relative",
        "resolution: 0.050000",
        "origin: [-10.0, -5.5, 0.0]",
        "negate: 1",
        "occupied_thresh: 0.65",
        "free_thresh: 0.25",
        "mode: scale",
        "start: [0.3, 0.4, 1.57]",
        "unknown_key: whatever",
        "",
      ].join("\n"),
    );
    assert.deepEqual(problems, []);
    assert.deepEqual(fields, {
      image: "maps/office.pgm",
      resolution: 0.05,
      origin: [-10, -5.5, 0],
      negate: true,
      occupiedThresh: 0.65,
      freeThresh: 0.25,
      mode: "scale",
      start: [0.3, 0.4, 1.57],
    });
  });

  test("quoted strings, CRLF, booleans, numbers as PyYAML reads them", () => {
    const { fields, problems } = parseMapYaml("image: 'my map.png'\r\nnegate: false\r\nresolution: 1.0e-2\r\nfree_thresh: .25\r\n");
    assert.deepEqual(problems, []);
    assert.deepEqual(fields, { image: "my map.png", negate: false, resolution: 0.01, freeThresh: 0.25 });
    // YAML 1.1 has no float without a dot: the server reads 1e-2 as a string, and refuses it
    assert.match(parseMapYaml("resolution: 1e-2\n").problems[0] ?? "", /resolution should be a positive number/);
  });

  test("says which line it could not read, and keeps the rest", () => {
    const { fields, problems } = parseMapYaml("resolution: fine\norigin: [0, 0]\n  nested: 1\nnegate: 2\nfree_thresh: 1.5\nmode: raw\njunk\nfree_thresh: 0.1\n");
    assert.deepEqual(fields, { freeThresh: 0.1 });
    assert.equal(problems.length, 7);
    assert.match(problems[0] ?? "", /^line 1: resolution should be a positive number/);
    assert.match(problems[1] ?? "", /^line 2: origin should be \[x, y, yaw\]/);
    assert.match(problems[2] ?? "", /^line 3: indented/);
    assert.match(problems[6] ?? "", /^line 7: not key: value/);
  });

  test("a YAML is known by its name or type", () => {
    assert.equal(isYamlFile("map.yaml"), true);
    assert.equal(isYamlFile("MAP.YML"), true);
    assert.equal(isYamlFile("notes", "application/yaml"), true);
    assert.equal(isYamlFile("notes", "application/x-yaml"), true);
    assert.equal(isYamlFile("maze.png", "image/png"), false);
    assert.equal(isYamlFile("yaml.png"), false);
  });
});

describe("PGM, which browsers do not decode", () => {
  const bytes = (text: string, data: number[] = []): Uint8Array =>
    new Uint8Array([...new TextEncoder().encode(text), ...data]);

  test("binary 8-bit with a comment", () => {
    const image = decodePgm(bytes("P5\n# made by map_saver\n3 2\n255\n", [0, 205, 254, 255, 10, 20]));
    assert.ok(image);
    assert.deepEqual([image.width, image.height], [3, 2]);
    assert.deepEqual(Array.from(image.grey), [0, 205, 254, 255, 10, 20]);
  });

  test("16-bit samples are divided by 257, other maxvals scaled, plain P2 read", () => {
    const wide = decodePgm(bytes("P5 2 1 65535\n", [0xff, 0xff, 0x01, 0x01]));
    assert.deepEqual(Array.from(wide?.grey ?? []), [255, 1]);
    const plain = decodePgm(bytes("P2\n2 2\n15\n0 15\n 7 8\n"));
    assert.deepEqual(Array.from(plain?.grey ?? []), [0, 255, 119, 136]);
  });

  test("not a PGM, or cut short: null", () => {
    assert.equal(decodePgm(bytes("\x89PNG....")), null);
    assert.equal(decodePgm(bytes("P5\n4 4\n255\n", [1, 2, 3])), null);
    assert.equal(decodePgm(bytes("P5\n0 4\n255\n")), null);
  });
});

describe("the preview's size and words", () => {
  test("a large image is reduced to the preview's device pixels, a small one kept", () => {
    assert.deepEqual(workingSize(3000, 2500, 300, 1), { width: 300, height: 250 });
    assert.deepEqual(workingSize(3000, 2500, 300, 2), { width: 600, height: 500 });
    assert.deepEqual(workingSize(160, 120, 300, 2), { width: 160, height: 120 });
  });

  test("preview points and world points, with the origin", () => {
    const origin = [-1, 2] as const;
    const p = previewToWorldAt(30, 45, 1.5, 100, 0.02, origin);
    assert.ok(Math.abs(p.x - (-1 + 20 * 0.02)) < 1e-12);
    assert.ok(Math.abs(p.y - (2 + 70 * 0.02)) < 1e-12);
    const back = worldToPreview(p.x, p.y, 1.5, 100, 0.02, origin);
    assert.ok(Math.abs(back.px - 30) < 1e-9 && Math.abs(back.py - 45) < 1e-9);
  });

  test("the size in the hint is the image's own", () => {
    assert.equal(describeImage(3000, 2500, 0.01), "30.00 × 25.00 m (3000 × 2500 px)");
    assert.equal(describeImage(160, 120, 0.02), "3.20 × 2.40 m (160 × 120 px)");
  });
});
