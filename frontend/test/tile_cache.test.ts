import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { CELL_COLOURS, cellGrey, cellsToRgba, OCCUPIED_CELL, type TileSurface, TileCache, UNKNOWN_CELL } from "../src/tile_cache";

/** Surfaces that remember what was painted on them. */
function fakeSurfaces(): { make: (size: number) => TileSurface; painted: Uint8ClampedArray[] } {
  const painted: Uint8ClampedArray[] = [];
  return {
    painted,
    make: (size: number) => ({
      image: { size } as unknown as CanvasImageSource,
      put: (rgba: Uint8ClampedArray) => {
        assert.equal(rgba.length, size * size * 4);
        painted.push(rgba.slice());
      },
    }),
  };
}

function tiles(size: number, list: [number, number, number][]): { xy: Int32Array; cells: Uint8Array } {
  const xy = new Int32Array(list.flatMap(([tx, ty]) => [tx, ty]));
  const cells = new Uint8Array(list.length * size * size);
  list.forEach(([, , value], i) => cells.fill(value, i * size * size, (i + 1) * size * size));
  return { xy, cells };
}

describe("cell colours", () => {
  test("free is white, occupied black, unknown transparent, in between grey", () => {
    const rgba = cellsToRgba(new Uint8Array([0, 254, UNKNOWN_CELL, 127, 49, 166]));
    assert.deepEqual([...rgba.slice(0, 4)], [255, 255, 255, 255]);
    assert.deepEqual([...rgba.slice(4, 8)], [0, 0, 0, 255]);
    assert.deepEqual([...rgba.slice(8, 12)], [0, 0, 0, 0]);
    assert.deepEqual([...rgba.slice(12, 16)], [158, 158, 158, 255]); // p = 0.5
    assert.deepEqual([...rgba.slice(16, 20)], [255, 255, 255, 255]); // p = 0.193: free
    assert.deepEqual([...rgba.slice(20, 24)], [0, 0, 0, 255]); // p = 0.654: occupied
    assert.equal(CELL_COLOURS.length, 256);
  });

  test("the grey ramp darkens monotonically", () => {
    for (let v = 1; v < 255; v += 1) assert.ok(cellGrey(v) <= cellGrey(v - 1), `at ${v}`);
  });
});

describe("TileCache", () => {
  test("takes a frame's tiles, counts them and their occupied cells, and knows the bounds", () => {
    const fake = fakeSurfaces();
    const cache = new TileCache(fake.make);
    cache.clear(4, 0.01);
    const { xy, cells } = tiles(4, [
      [0, 0, 0],
      [-1, 2, 254],
      [3, -1, UNKNOWN_CELL],
    ]);
    assert.equal(cache.apply(xy, cells), 3);
    assert.equal(cache.size, 3);
    assert.equal(cache.occupiedCells, 16);
    assert.equal(cache.knownCells, 32);
    const b = cache.bounds();
    assert.ok(b !== null);
    assert.ok(Math.abs(b.minX - -0.04) < 1e-12 && Math.abs(b.maxX - 0.16) < 1e-12);
    assert.ok(Math.abs(b.minY - -0.04) < 1e-12 && Math.abs(b.maxY - 0.12) < 1e-12);
    assert.deepEqual(cache.get(-1, 2)?.cells[0], 254);
  });

  test("copies the cells, so the frame's buffer can go", () => {
    const cache = new TileCache(fakeSurfaces().make);
    cache.clear(2, 0.01);
    const { xy, cells } = tiles(2, [[0, 0, 0]]);
    cache.apply(xy, cells);
    cells.fill(254);
    assert.equal(cache.get(0, 0)?.cells[0], 0);
  });

  test("repaints a block's bitmap only when one of its tiles changed", () => {
    const fake = fakeSurfaces();
    const cache = new TileCache(fake.make, 4); // tiles of 2 cells, blocks of 2 x 2 tiles
    cache.clear(2, 0.01);
    assert.equal(cache.perBlock, 2);
    const first = tiles(2, [
      [0, 0, 0],
      [1, 0, 0],
      [2, 0, 0], // the next block to the right
    ]);
    cache.apply(first.xy, first.cells);
    assert.equal(cache.blocks.size, 2);
    assert.equal(cache.stale, 2);
    for (const block of cache.blocks.values()) cache.bitmap(block);
    assert.equal(cache.paints, 2);
    assert.equal(cache.stale, 0);
    for (const block of cache.blocks.values()) cache.bitmap(block); // nothing changed
    assert.equal(cache.paints, 2);

    const update = tiles(2, [[1, 0, 254]]);
    cache.apply(update.xy, update.cells);
    assert.equal(cache.size, 3); // replaced, not added
    assert.equal(cache.stale, 1);
    assert.equal(cache.occupiedCells, 4);
    for (const block of cache.blocks.values()) cache.bitmap(block);
    assert.equal(cache.paints, 3);
  });

  test("places each tile in its block rows-down, and leaves missing tiles transparent", () => {
    const fake = fakeSurfaces();
    const cache = new TileCache(fake.make, 4);
    cache.clear(2, 0.01);
    // tile (0, 1) is the block's upper-left quarter: its cells 0 (free), row 1 occupied
    const xy = new Int32Array([0, 1, 1, 0]);
    const cells = new Uint8Array([0, 0, 254, 254, /* tile (1, 0): */ 0, 254, 0, 254]);
    cache.apply(xy, cells);
    const block = cache.blockOf(0, 0);
    assert.ok(block !== undefined);
    cache.bitmap(block);
    const rgba = fake.painted[0];
    assert.ok(rgba !== undefined);
    const grey = (row: number, col: number): number => {
      const i = (row * 4 + col) * 4;
      return rgba[i + 3] === 0 ? -1 : (rgba[i] as number); // -1: transparent (unknown)
    };
    const picture = [0, 1, 2, 3].map((row) => [0, 1, 2, 3].map((col) => grey(row, col)));
    assert.deepEqual(picture, [
      [255, 255, -1, -1],
      [0, 0, -1, -1],
      [-1, -1, 255, 0],
      [-1, -1, 255, 0],
    ]);
    assert.deepEqual(cache.blockRect(block), { x0: 0, y0: 0, side: 0.04 });
  });

  test("without time to paint, answers the old bitmap or none", () => {
    const fake = fakeSurfaces();
    const cache = new TileCache(fake.make);
    cache.clear(2, 0.01);
    const t = tiles(2, [[0, 0, 0]]);
    cache.apply(t.xy, t.cells);
    const block = cache.blockOf(0, 0);
    assert.ok(block !== undefined);
    assert.equal(cache.bitmap(block, false), null); // never painted
    const painted = cache.bitmap(block);
    assert.ok(painted !== null);
    const u = tiles(2, [[0, 0, 254]]);
    cache.apply(u.xy, u.cells);
    assert.equal(cache.bitmap(block, false), painted); // out of date, but something to draw
    assert.equal(cache.paints, 1);
    assert.equal(cache.stale, 1);
  });

  test("clear forgets every tile", () => {
    const cache = new TileCache(fakeSurfaces().make);
    cache.clear(2, 0.01);
    const t = tiles(2, [[0, 0, 254]]);
    cache.apply(t.xy, t.cells);
    cache.clear(8, 0.05);
    assert.equal(cache.size, 0);
    assert.equal(cache.blocks.size, 0);
    assert.equal(cache.occupiedCells, 0);
    assert.equal(cache.bounds(), null);
    assert.equal(cache.tileSize, 8);
  });

  test("visible gives only the blocks meeting the rectangle", () => {
    const cache = new TileCache(fakeSurfaces().make, 10); // blocks of one 10-cell tile
    cache.clear(10, 0.01); // 10 cm
    const list: [number, number, number][] = [];
    for (let tx = -5; tx < 5; tx += 1) for (let ty = -5; ty < 5; ty += 1) list.push([tx, ty, 0]);
    const t = tiles(10, list);
    cache.apply(t.xy, t.cells);
    const seen = [...cache.visible({ minX: 0.05, minY: -0.05, maxX: 0.15, maxY: 0.05 })]
      .map((block) => `${block.bx},${block.by}`)
      .sort();
    assert.deepEqual(seen, ["0,-1", "0,0", "1,-1", "1,0"]);
    assert.equal([...cache.visible({ minX: -10, minY: -10, maxX: 10, maxY: 10 })].length, 100);
  });

  test("a big map is a few large blocks", () => {
    const cache = new TileCache(fakeSurfaces().make);
    cache.clear(32, 0.01);
    const list: [number, number, number][] = [];
    for (let tx = 0; tx < 32; tx += 1) for (let ty = 0; ty < 32; ty += 1) list.push([tx, ty, 0]);
    const t = tiles(32, list);
    cache.apply(t.xy, t.cells);
    assert.equal(cache.size, 1024);
    assert.equal(cache.blocks.size, 16); // 256-cell blocks of 8 x 8 tiles
  });

  test("rejects cells that do not match the tile count", () => {
    const cache = new TileCache(fakeSurfaces().make);
    cache.clear(4, 0.01);
    assert.throws(() => cache.apply(new Int32Array([0, 0]), new Uint8Array(8)), /expected 1 tiles/);
  });

  test("the occupied threshold is map_server's 0.65", () => {
    assert.equal(OCCUPIED_CELL, 166);
    assert.ok(OCCUPIED_CELL / 254 >= 0.65 && (OCCUPIED_CELL - 1) / 254 < 0.65);
  });
});
