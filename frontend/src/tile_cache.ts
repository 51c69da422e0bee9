/**
 * The map as the dashboard holds it: one entry per tile with its cells (as the frames carry
 * them: rows-down, 0…254 = round(254·p(occupied)), 255 unknown), and cached bitmaps of them,
 * one per block of G × G tiles (256 × 256 cells by default).
 *
 * A bitmap is repainted only when one of its tiles changed since it was last painted, and only
 * when it is about to be drawn, so a frame that changes 3 tiles of a 400-tile map costs at most
 * 3 repaints, and a zoomed-out 4096² map is a few hundred draws, not 16,000. Painting goes
 * through a `SurfaceFactory` so the cache runs (and is tested) without a DOM;
 * `browserSurfaces` is the real one (OffscreenCanvas, or a canvas element).
 */

export const UNKNOWN_CELL = 255;
/** Cells at or above this value count as occupied (p(occupied) ≥ 0.65, the map_server threshold). */
export const OCCUPIED_CELL = Math.ceil(254 * 0.65);

/** Where a tile's pixels go: `put` replaces them all (RGBA, rows-down, size × size). */
export interface TileSurface {
  readonly image: CanvasImageSource;
  put(rgba: Uint8ClampedArray): void;
}

export type SurfaceFactory = (size: number) => TileSurface;

export interface Tile {
  readonly tx: number;
  readonly ty: number;
  cells: Uint8Array;
  occupied: number;
  known: number;
}

/**
 * A square of G × G tiles drawn as one cached bitmap (G = blockCells / tileSize): few, large
 * bitmaps keep a zoomed-out view of a big map to a few hundred draws a frame, where one bitmap
 * per tile would need thousands. A block is repainted only when one of its tiles changed.
 */
export interface Block {
  readonly bx: number;
  readonly by: number;
  /** Grows with every change of one of its tiles. */
  version: number;
  /** The version the bitmap shows; -1 before it is first painted. */
  paintedVersion: number;
  surface: TileSurface | null;
  tiles: number;
}

export interface Bounds {
  minX: number;
  minY: number;
  maxX: number;
  maxY: number;
}

/** map_server's thresholds: free at p(occupied) ≤ 0.196, occupied at ≥ 0.65. */
export const FREE_P = 0.196;
export const OCCUPIED_P = 0.65;

/**
 * The grey of a known cell: white where map_server would call it free, black where occupied,
 * and in between a ramp from light (235) to dark grey (120), so barely-seen cells stay light.
 */
export function cellGrey(value: number): number {
  const p = value / 254;
  if (p <= FREE_P) return 255;
  if (p >= OCCUPIED_P) return 0;
  return Math.round(235 - ((p - FREE_P) / (OCCUPIED_P - FREE_P)) * 115);
}

/** RGBA of each cell value, as little-endian 32-bit words (R in the lowest byte). */
export const CELL_COLOURS: Uint32Array = (() => {
  const table = new Uint32Array(256);
  for (let value = 0; value < 256; value += 1) {
    if (value === UNKNOWN_CELL) {
      table[value] = 0; // transparent: the renderer's grey (or the true world) shows through
    } else {
      const grey = cellGrey(value);
      table[value] = (0xff << 24) | (grey << 16) | (grey << 8) | grey;
    }
  }
  return table;
})();

/** Paint tile cells into an RGBA buffer (allocated when `out` is not given). */
export function cellsToRgba(cells: Uint8Array, out?: Uint8ClampedArray): Uint8ClampedArray {
  const rgba = out ?? new Uint8ClampedArray(cells.length * 4);
  const words = new Uint32Array(rgba.buffer, rgba.byteOffset, cells.length);
  for (let i = 0; i < cells.length; i += 1) {
    words[i] = CELL_COLOURS[cells[i] as number] as number;
  }
  return rgba;
}

function key(x: number, y: number): string {
  return `${x},${y}`;
}

/** Cells per block side by default: 256 × 256-pixel bitmaps. */
export const BLOCK_CELLS = 256;

export class TileCache {
  readonly tiles = new Map<string, Tile>();
  readonly blocks = new Map<string, Block>();
  tileSize = 32;
  resolutionM = 0.01;
  /** Tiles per block side. */
  perBlock = 8;
  /** How many block bitmaps were (re)painted so far: the tests and the debug hook read it. */
  paints = 0;
  private version = 0;
  private rgba: Uint8ClampedArray = new Uint8ClampedArray(0);
  private bbox: Bounds | null = null;
  private occupiedTotal = 0;
  private knownTotal = 0;

  constructor(
    private readonly makeSurface: SurfaceFactory,
    private readonly blockCells = BLOCK_CELLS,
  ) {
    this.clear(this.tileSize, this.resolutionM);
  }

  /** Forget every tile (a snapshot or a new session), keeping nothing of the old map. */
  clear(tileSize: number, resolutionM: number): void {
    this.tiles.clear();
    this.blocks.clear();
    this.setTileSize(tileSize);
    this.resolutionM = resolutionM;
    this.bbox = null;
    this.occupiedTotal = 0;
    this.knownTotal = 0;
  }

  /** Change the tile size (only while there are no tiles). */
  setTileSize(tileSize: number): void {
    if (this.tiles.size > 0 && tileSize !== this.tileSize) {
      throw new Error(`the tile size changed from ${this.tileSize} to ${tileSize} without a snapshot`);
    }
    this.tileSize = tileSize;
    this.perBlock = Math.max(1, Math.floor(this.blockCells / tileSize));
  }

  /** Block side in cells. */
  get blockSide(): number {
    return this.perBlock * this.tileSize;
  }

  /**
   * Take the tiles of a frame: `xy` holds (tx, ty) pairs, `cells` their size × size cells
   * one after the other. A tile that exists is replaced. Returns how many tiles it took.
   */
  apply(xy: Int32Array, cells: Uint8Array): number {
    const size = this.tileSize;
    const per = size * size;
    const count = xy.length / 2;
    if (cells.length !== count * per) {
      throw new Error(
        `tile_cells has ${cells.length} cells, expected ${count} tiles × ${size}² = ${count * per}`,
      );
    }
    for (let i = 0; i < count; i += 1) {
      const tx = xy[2 * i] as number;
      const ty = xy[2 * i + 1] as number;
      const copy = cells.slice(i * per, (i + 1) * per); // the frame's buffer may go
      let occupied = 0;
      let known = 0;
      for (let c = 0; c < per; c += 1) {
        const value = copy[c] as number;
        if (value !== UNKNOWN_CELL) {
          known += 1;
          if (value >= OCCUPIED_CELL) occupied += 1;
        }
      }
      const k = key(tx, ty);
      const tile = this.tiles.get(k);
      if (tile === undefined) {
        this.tiles.set(k, { tx, ty, cells: copy, occupied, known });
        this.grow(tx, ty);
      } else {
        this.occupiedTotal -= tile.occupied;
        this.knownTotal -= tile.known;
        tile.cells = copy;
        tile.occupied = occupied;
        tile.known = known;
      }
      this.occupiedTotal += occupied;
      this.knownTotal += known;
      this.touch(tx, ty, tile === undefined);
    }
    return count;
  }

  get size(): number {
    return this.tiles.size;
  }

  /** Cells at p(occupied) ≥ 0.65 over every tile. */
  get occupiedCells(): number {
    return this.occupiedTotal;
  }

  get knownCells(): number {
    return this.knownTotal;
  }

  /** Blocks changed since their bitmap was painted. */
  get stale(): number {
    let n = 0;
    for (const block of this.blocks.values()) if (block.paintedVersion !== block.version) n += 1;
    return n;
  }

  get(tx: number, ty: number): Tile | undefined {
    return this.tiles.get(key(tx, ty));
  }

  /** The block holding tile (tx, ty). */
  blockOf(tx: number, ty: number): Block | undefined {
    return this.blocks.get(key(Math.floor(tx / this.perBlock), Math.floor(ty / this.perBlock)));
  }

  /** The map's extent in metres (map frame), or null while there are no tiles. */
  bounds(): Bounds | null {
    return this.bbox === null ? null : { ...this.bbox };
  }

  /** The block's square in metres: [x0, x0 + side) × [y0, y0 + side). */
  blockRect(block: Block): { x0: number; y0: number; side: number } {
    const side = this.blockSide * this.resolutionM;
    return { x0: block.bx * side, y0: block.by * side, side };
  }

  /**
   * The block's bitmap (blockSide × blockSide pixels, rows down: row 0 is its top edge),
   * repainted first if one of its tiles changed. With `paint` false (the frame's time for
   * painting is used up) it answers the bitmap as last painted, possibly out of date, or null
   * when it was never painted.
   */
  bitmap(block: Block, paint = true): CanvasImageSource | null {
    if (!paint && block.paintedVersion !== block.version) {
      return block.surface === null || block.paintedVersion < 0 ? null : block.surface.image;
    }
    const side = this.blockSide;
    if (block.surface === null) {
      block.surface = this.makeSurface(side);
    }
    if (block.paintedVersion !== block.version) {
      if (this.rgba.length !== side * side * 4) {
        this.rgba = new Uint8ClampedArray(side * side * 4);
      }
      this.paintBlock(block, this.rgba);
      block.surface.put(this.rgba);
      block.paintedVersion = block.version;
      this.paints += 1;
    }
    return block.surface.image;
  }

  /** Blocks whose square meets the rectangle (metres, map frame): what a view needs to draw. */
  *visible(rect: Bounds): Iterable<Block> {
    const side = this.blockSide * this.resolutionM;
    const minX = Math.floor(rect.minX / side);
    const maxX = Math.floor(rect.maxX / side);
    const minY = Math.floor(rect.minY / side);
    const maxY = Math.floor(rect.maxY / side);
    const span = (maxX - minX + 1) * (maxY - minY + 1);
    if (span < this.blocks.size) {
      for (let by = minY; by <= maxY; by += 1) {
        for (let bx = minX; bx <= maxX; bx += 1) {
          const block = this.blocks.get(key(bx, by));
          if (block !== undefined) yield block;
        }
      }
      return;
    }
    for (const block of this.blocks.values()) {
      if (block.bx >= minX && block.bx <= maxX && block.by >= minY && block.by <= maxY) {
        yield block;
      }
    }
  }

  private touch(tx: number, ty: number, added: boolean): void {
    const bx = Math.floor(tx / this.perBlock);
    const by = Math.floor(ty / this.perBlock);
    const k = key(bx, by);
    let block = this.blocks.get(k);
    if (block === undefined) {
      block = { bx, by, version: 0, paintedVersion: -1, surface: null, tiles: 0 };
      this.blocks.set(k, block);
    }
    if (added) block.tiles += 1;
    this.version += 1;
    block.version = this.version;
  }

  /** The block's cells as RGBA: each of its tiles at its place, missing tiles transparent. */
  private paintBlock(block: Block, rgba: Uint8ClampedArray): void {
    const size = this.tileSize;
    const g = this.perBlock;
    const side = this.blockSide;
    const words = new Uint32Array(rgba.buffer, rgba.byteOffset, side * side);
    if (block.tiles < g * g) words.fill(0);
    for (let j = 0; j < g; j += 1) {
      for (let i = 0; i < g; i += 1) {
        const tile = this.tiles.get(key(block.bx * g + i, block.by * g + j));
        if (tile === undefined) continue;
        const cells = tile.cells;
        // rows down: the block's top tile row (j = g - 1) starts at pixel row 0
        const top = (g - 1 - j) * size;
        const left = i * size;
        for (let r = 0; r < size; r += 1) {
          const row = (top + r) * side + left;
          const from = r * size;
          for (let c = 0; c < size; c += 1) {
            words[row + c] = CELL_COLOURS[cells[from + c] as number] as number;
          }
        }
      }
    }
  }

  private grow(tx: number, ty: number): void {
    const side = this.tileSize * this.resolutionM;
    const x0 = tx * side;
    const y0 = ty * side;
    if (this.bbox === null) {
      this.bbox = { minX: x0, minY: y0, maxX: x0 + side, maxY: y0 + side };
      return;
    }
    this.bbox.minX = Math.min(this.bbox.minX, x0);
    this.bbox.minY = Math.min(this.bbox.minY, y0);
    this.bbox.maxX = Math.max(this.bbox.maxX, x0 + side);
    this.bbox.maxY = Math.max(this.bbox.maxY, y0 + side);
  }
}

/** Block bitmaps in the browser: an OffscreenCanvas each (a canvas element without it). */
export function browserSurfaces(size: number): TileSurface {
  const canvas: OffscreenCanvas | HTMLCanvasElement =
    typeof OffscreenCanvas !== "undefined"
      ? new OffscreenCanvas(size, size)
      : Object.assign(document.createElement("canvas"), { width: size, height: size });
  const context = canvas.getContext("2d") as
    | OffscreenCanvasRenderingContext2D
    | CanvasRenderingContext2D
    | null;
  if (context === null) {
    throw new Error("this browser gives no 2D canvas context for the map tiles");
  }
  return {
    image: canvas,
    put(rgba: Uint8ClampedArray): void {
      context.putImageData(new ImageData(rgba as Uint8ClampedArray<ArrayBuffer>, size, size), 0, 0);
    },
  };
}
