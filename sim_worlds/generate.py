"""Regenerate the bundled worlds: ``python sim_worlds/generate.py [--out DIR]``.

Each world is drawn as a numpy array (0 = wall, 255 = floor) at 1 cm per pixel
and written as an 8-bit PNG plus its ROS map_server YAML with our ``start``.
Mazes come from a seeded random generator, so running this again rewrites the
same files; edit this script, not the PNGs. Needs only numpy and Pillow.
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

RESOLUTION_M = 0.01  # 1 px = 1 cm: EV3 scale
WALL_PX = 3  # every wall is 3 cm thick, including the outer border
SEED = 2024  # the student project's year; changing it changes the mazes
MIN_START_CLEARANCE_M = 0.12
FREE, WALL = 255, 0

Cell = tuple[int, int]  # (row, col) in a grid maze, row 0 at the top


@dataclass(frozen=True)
class Drawn:
    """A drawn world: pixels (row 0 at the top) and a start pose in world metres/radians."""

    name: str
    pixels: np.ndarray
    start: tuple[float, float, float]


def to_world(pixels: np.ndarray, col_px: float, row_px: float) -> tuple[float, float]:
    """World (x, y) of an image position given in pixels (origin at the lower-left corner)."""
    return col_px * RESOLUTION_M, (pixels.shape[0] - row_px) * RESOLUTION_M


# --- grid mazes ---------------------------------------------------------------------------------


def spans(sizes_px: Sequence[int]) -> list[tuple[int, int]]:
    """[start, end) pixel spans of grid cells of the given sizes, separated by walls."""
    out, pos = [], WALL_PX
    for size in sizes_px:
        out.append((pos, pos + size))
        pos += size + WALL_PX
    return out


def perfect_maze(
    rows: int,
    cols: int,
    rng: np.random.Generator,
    *,
    straight: float = 0.0,
    avenues: Sequence[Sequence[Cell]] = (),
) -> set[frozenset[Cell]]:
    """Passages of a perfect maze (a spanning tree) by randomized depth-first search.

    ``straight`` is the chance of carrying on in the same direction where that is
    possible, which makes corridors longer. ``avenues`` are straight runs of cells
    carved first (they must not form a cycle); the maze grows out of them, so each
    stays one long corridor with a few side openings. The defaults draw exactly what
    the plain algorithm draws, so the older worlds stay the same.
    """
    passages: set[frozenset[Cell]] = set()
    heading: dict[Cell, Cell] = {}  # the step that reached a cell, to carry on straight
    for avenue in avenues:
        for a, b in itertools.pairwise(avenue):
            passages.add(frozenset((a, b)))
    stack: list[Cell] = sorted({cell for avenue in avenues for cell in avenue}) or [(0, 0)]
    seen = set(stack)
    while stack:
        r, c = stack[-1]
        options = [
            (r + dr, c + dc)
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
            if 0 <= r + dr < rows and 0 <= c + dc < cols and (r + dr, c + dc) not in seen
        ]
        if not options:
            stack.pop()
            continue
        ahead = [o for o in options if heading.get((r, c)) == (o[0] - r, o[1] - c)]
        if straight > 0.0 and ahead and rng.random() < straight:
            nxt = ahead[0]
        else:
            nxt = options[int(rng.integers(len(options)))]
        passages.add(frozenset(((r, c), nxt)))
        heading[nxt] = (nxt[0] - r, nxt[1] - c)
        seen.add(nxt)
        stack.append(nxt)
    return passages


def add_loops(
    passages: set[frozenset[Cell]], rows: int, cols: int, count: int, rng: np.random.Generator
) -> set[frozenset[Cell]]:
    """Open ``count`` more interior walls; each one closes a new cycle in the tree."""
    walls = sorted(
        (
            frozenset(((r, c), (r + dr, c + dc)))
            for r in range(rows)
            for c in range(cols)
            for dr, dc in ((1, 0), (0, 1))
            if r + dr < rows and c + dc < cols
        ),
        key=sorted,
    )
    closed = [w for w in walls if w not in passages]
    picks = rng.choice(len(closed), size=count, replace=False)
    return passages | {closed[int(i)] for i in sorted(picks)}


def draw_grid_maze(
    col_widths_px: Sequence[int], row_heights_px: Sequence[int], passages: set[frozenset[Cell]]
) -> np.ndarray:
    """Carve cells and the passages between them out of solid wall."""
    xs, ys = spans(col_widths_px), spans(row_heights_px)
    pixels = np.full((ys[-1][1] + WALL_PX, xs[-1][1] + WALL_PX), WALL, dtype=np.uint8)
    for y0, y1 in ys:
        for x0, x1 in xs:
            pixels[y0:y1, x0:x1] = FREE
    for passage in passages:
        (r0, c0), (r1, c1) = sorted(passage)
        if r0 == r1:  # east-west neighbours: open the wall between the columns
            pixels[ys[r0][0] : ys[r0][1], xs[c0][1] : xs[c1][0]] = FREE
        else:  # north-south neighbours
            pixels[ys[r0][1] : ys[r1][0], xs[c0][0] : xs[c0][1]] = FREE
    return pixels


def cell_start(
    pixels: np.ndarray,
    col_widths_px: Sequence[int],
    row_heights_px: Sequence[int],
    passages: set[frozenset[Cell]],
    cell: Cell,
) -> tuple[float, float, float]:
    """Start in the middle of a grid cell, facing one of its open sides."""
    xs, ys = spans(col_widths_px), spans(row_heights_px)
    r, c = cell
    x, y = to_world(pixels, (xs[c][0] + xs[c][1]) / 2, (ys[r][0] + ys[r][1]) / 2)
    headings = {(0, 1): 0.0, (-1, 0): math.pi / 2, (0, -1): math.pi, (1, 0): -math.pi / 2}
    for (dr, dc), theta in headings.items():
        if frozenset((cell, (r + dr, c + dc))) in passages:
            return x, y, theta
    raise AssertionError(f"cell {cell} has no open side")


# --- the worlds ---------------------------------------------------------------------------------


def arena() -> Drawn:
    """The student project's test arena: an empty walled room, 1.20 x 0.90 m inside."""
    inside_w, inside_h = 120, 90
    pixels = np.full((inside_h + 2 * WALL_PX, inside_w + 2 * WALL_PX), WALL, dtype=np.uint8)
    pixels[WALL_PX:-WALL_PX, WALL_PX:-WALL_PX] = FREE
    x, y = to_world(pixels, pixels.shape[1] / 2, pixels.shape[0] / 2)
    return Drawn("arena", pixels, (x, y, 0.0))


def labyrinth(rng: np.random.Generator) -> Drawn:
    """A perfect maze like the student project's: 5 x 4 cells, 45 cm corridors, about 2.4 x 1.95 m."""
    widths, heights = [45] * 5, [45] * 4
    passages = perfect_maze(len(heights), len(widths), rng)
    pixels = draw_grid_maze(widths, heights, passages)
    start = cell_start(pixels, widths, heights, passages, (len(heights) - 1, 0))
    return Drawn("labyrinth", pixels, start)


def loops(rng: np.random.Generator) -> Drawn:
    """A 6 x 6 maze with five extra openings (cycles), corridors 35-60 cm, about 3 x 3 m."""
    widths = [45, 55, 35, 60, 40, 50]
    heights = [50, 40, 60, 35, 55, 45]
    passages = add_loops(perfect_maze(len(heights), len(widths), rng), 6, 6, 5, rng)
    pixels = draw_grid_maze(widths, heights, passages)
    start = cell_start(pixels, widths, heights, passages, (len(heights) - 1, 0))
    return Drawn("loops", pixels, start)


def office() -> Drawn:
    """An office floor, 4 x 3 m: a lobby, a 50 cm corridor, five rooms off it through doorways.

    Two extra doorways (lobby to the lower-left room, between two upper rooms)
    close loops; a desk in the lobby and a pillar in a room are obstacles.
    """
    h, w, t = 300, 400, WALL_PX
    pixels = np.full((h, w), FREE, dtype=np.uint8)

    def wall(x0: int, x1: int, y0: int, y1: int) -> None:
        pixels[y0:y1, x0:x1] = WALL

    def door(x0: int, x1: int, y0: int, y1: int) -> None:
        pixels[y0:y1, x0:x1] = FREE

    for x0, x1, y0, y1 in ((0, w, 0, t), (0, w, h - t, h), (0, t, 0, h), (w - t, w, 0, h)):
        wall(x0, x1, y0, y1)  # the outer walls
    corridor_y0, corridor_y1 = 128, 178  # 50 cm corridor from the lobby to the east wall
    wall(120, 120 + t, 0, h)  # lobby | the rest
    door(120, 120 + t, corridor_y0, corridor_y1)  # the corridor opens into the lobby
    door(120, 120 + t, 220, 260)  # lobby -> lower-left room, 40 cm
    wall(120, w, corridor_y0 - t, corridor_y0)  # corridor walls
    wall(120, w, corridor_y1, corridor_y1 + t)
    wall(212, 212 + t, 0, corridor_y0)  # three upper rooms, about 0.9 x 1.2 m
    wall(305, 305 + t, 0, corridor_y0)
    wall(258, 258 + t, corridor_y1, h)  # two lower rooms, about 1.35 x 1.15 m
    for x0 in (150, 240, 335):  # 40 cm doorways into the upper rooms
        door(x0, x0 + 40, corridor_y0 - t, corridor_y0)
    for x0 in (170, 300):  # and into the lower rooms
        door(x0, x0 + 40, corridor_y1, corridor_y1 + t)
    door(305, 305 + t, 40, 80)  # between the two upper-right rooms
    wall(45, 75, 40, 60)  # a desk in the lobby, 30 x 20 cm
    wall(324, 334, 234, 244)  # a pillar in the lower-right room, 10 x 10 cm

    x, y = to_world(pixels, 61.5, (corridor_y0 + corridor_y1) / 2)  # lobby, facing the corridor
    return Drawn("office", pixels, (x, y, 0.0))


def hexagon() -> Drawn:
    """A hexagonal hall, 2.6 m across, with three boards reaching in from its walls and a
    pillar: no two walls at right angles except by chance, the case the right-angle prior
    (backend/slam/wall_directions.py) has to notice and switch itself off for."""
    size = 270
    image = Image.new("L", (size, size), WALL)
    draw = ImageDraw.Draw(image)
    centre, radius = size / 2, 130.0
    corners = [
        (
            centre + radius * math.cos(math.radians(60 * k)),
            centre + radius * math.sin(math.radians(60 * k)),
        )
        for k in range(6)
    ]
    draw.polygon(corners, fill=FREE)
    draw.line([*corners, corners[0]], fill=WALL, width=WALL_PX)
    for k in (0, 2, 4):  # boards from the middle of every other wall, 75 cm long
        a = math.radians(60 * k + 30)
        inner, outer = radius * math.cos(math.radians(30)), radius * math.cos(math.radians(30)) - 75
        start = (centre + inner * math.cos(a), centre + inner * math.sin(a))
        end = (centre + outer * math.cos(a + 0.35), centre + outer * math.sin(a + 0.35))
        draw.line([start, end], fill=WALL, width=WALL_PX)
    draw.ellipse((centre - 8, centre - 8, centre + 8, centre + 8), fill=WALL)  # a round pillar
    pixels = np.array(image, dtype=np.uint8)
    x, y = to_world(pixels, centre - 60, centre + 45)
    return Drawn("hexagon", pixels, (x, y, math.pi / 2))


def large_maze(rng: np.random.Generator) -> Drawn:
    """A maze for exploring far: 16 x 12 cells of 50 cm, about 8.5 x 6.4 m.

    Two straight avenues cross it, one the whole width (8.45 m) and one the whole
    height (6.33 m), with only a few side openings: long featureless corridors, where
    odometry drifts along the corridor and the scans cannot tell. The rest is a maze
    biased towards straight corridors, with eight extra openings for loops.
    """
    rows, cols = 12, 16
    widths, heights = [50] * cols, [50] * rows
    avenues = [[(5, c) for c in range(cols)], [(r, 10) for r in range(rows)]]
    passages = perfect_maze(rows, cols, rng, straight=0.6, avenues=avenues)
    passages = add_loops(passages, rows, cols, 8, rng)
    pixels = draw_grid_maze(widths, heights, passages)
    start = cell_start(pixels, widths, heights, passages, (rows - 1, 0))
    return Drawn("large_maze", pixels, start)


def narrow_maze(rng: np.random.Generator) -> Drawn:
    """A tight maze: 10 x 8 cells of 26 cm, under twice the EV3's 14 cm, about 2.9 x 2.4 m.

    The robot has 6 cm to spare on each side in the middle of a corridor, so planning
    and wall following have to keep to the centre; three extra openings make loops.
    """
    rows, cols = 8, 10
    widths, heights = [26] * cols, [26] * rows
    passages = add_loops(perfect_maze(rows, cols, rng), rows, cols, 3, rng)
    pixels = draw_grid_maze(widths, heights, passages)
    start = cell_start(pixels, widths, heights, passages, (rows - 1, 0))
    return Drawn("narrow_maze", pixels, start)


def round_hall() -> Drawn:
    """A round hall 3 m across with a curved partition and three round pillars: no straight
    wall anywhere, so headings must come from matching curves (the right-angle prior finds
    nothing to hold on to), and the partition hides half the hall from the other."""
    size = 306
    image = Image.new("L", (size, size), WALL)
    draw = ImageDraw.Draw(image)
    centre, radius = size / 2, 150.0
    draw.ellipse((centre - radius, centre - radius, centre + radius, centre + radius), fill=FREE)
    draw.ellipse(
        (centre - radius, centre - radius, centre + radius, centre + radius),
        outline=WALL,
        width=WALL_PX,
    )
    # The partition: an arc of radius 75 cm about the centre, 200 degrees long, open to the
    # east, so the inner room is reached round either end of it.
    inner = 75.0
    draw.arc(
        (centre - inner, centre - inner, centre + inner, centre + inner),
        start=80,
        end=280,
        fill=WALL,
        width=WALL_PX,
    )
    for dx, dy, r in ((0.0, 0.0, 12.0), (105.0, -55.0, 9.0), (-20.0, 112.0, 10.0)):
        x, y = centre + dx, centre + dy
        draw.ellipse((x - r, y - r, x + r, y + r), fill=WALL)
    pixels = np.array(image, dtype=np.uint8)
    x, y = to_world(pixels, centre + 112, centre + 35)
    return Drawn("round_hall", pixels, (x, y, math.pi / 2))


def cave() -> Drawn:
    """A cave with no straight wall: a main chamber whose outline wanders smoothly (a sum of
    a few sines of the bearing), two side chambers reached through bends, and a boulder.
    What a curvature-tolerant heading cue and scan matching are for."""
    width, height = 360, 280
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)

    def blob(
        cx: float, cy: float, r: float, waves: Sequence[tuple[int, float, float]]
    ) -> np.ndarray:
        bearing = np.arctan2(ys - cy, xs - cx)
        outline = r + sum(a * np.cos(k * bearing + phase) for k, a, phase in waves)
        return np.hypot(xs - cx, ys - cy) < outline

    floor = blob(170, 150, 95, ((2, 14, 0.4), (3, 9, 1.9), (5, 5, 0.7)))
    floor |= blob(295, 85, 50, ((2, 8, 1.1), (3, 5, 2.5)))
    floor |= blob(75, 55, 42, ((2, 7, 0.2), (4, 4, 1.3)))
    # Bent passages into the side chambers: chains of discs 44 cm across.
    for points in (((240, 120), (262, 104), (280, 92)), ((120, 90), (100, 72), (85, 62))):
        for (x0, y0), (x1, y1) in itertools.pairwise(points):
            for t in np.linspace(0.0, 1.0, 12):
                floor |= np.hypot(xs - (x0 + t * (x1 - x0)), ys - (y0 + t * (y1 - y0))) < 22
    floor &= ~blob(200, 185, 16, ((3, 3, 0.5),))  # a boulder
    pixels = np.where(floor, FREE, WALL).astype(np.uint8)
    pixels[:WALL_PX, :] = pixels[-WALL_PX:, :] = WALL
    pixels[:, :WALL_PX] = pixels[:, -WALL_PX:] = WALL
    x, y = to_world(pixels, 130, 160)
    return Drawn("cave", pixels, (x, y, 0.0))


def all_worlds() -> list[Drawn]:
    """Every bundled world, drawn from one seeded generator in a fixed order (new worlds go
    last, so that they do not change the random draws of the older ones)."""
    rng = np.random.default_rng(SEED)
    return [
        arena(),
        labyrinth(rng),
        loops(rng),
        office(),
        hexagon(),
        large_maze(rng),
        narrow_maze(rng),
        round_hall(),
        cave(),
    ]


# --- output -------------------------------------------------------------------------------------


def start_clearance_m(pixels: np.ndarray, x_m: float, y_m: float) -> float:
    """Distance from the start to the nearest wall pixel's edge (brute force; images are small)."""
    rows, cols = np.nonzero(pixels == WALL)
    x_lo = cols * RESOLUTION_M
    y_lo = (pixels.shape[0] - 1 - rows) * RESOLUTION_M
    dx = np.maximum(np.maximum(x_lo - x_m, x_m - x_lo - RESOLUTION_M), 0.0)
    dy = np.maximum(np.maximum(y_lo - y_m, y_m - y_lo - RESOLUTION_M), 0.0)
    return float(np.hypot(dx, dy).min())


def yaml_text(drawn: Drawn) -> str:
    """The world's YAML, written by hand so that the file is stable and commented."""
    x, y, theta = drawn.start
    h, w = drawn.pixels.shape
    return (
        "# Generated by sim_worlds/generate.py: edit the generator, not this file.\n"
        f"# {drawn.name}: {w * RESOLUTION_M:.2f} x {h * RESOLUTION_M:.2f} m, "
        f"{w} x {h} px, dark pixels are walls.\n"
        f"image: {drawn.name}.png\n"
        f"resolution: {RESOLUTION_M}\n"
        "origin: [0.0, 0.0, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        f"start: [{x:.3f}, {y:.3f}, {theta:.6f}]\n"
    )


def write(drawn: Drawn, out_dir: Path) -> None:
    x, y, _theta = drawn.start
    clearance = start_clearance_m(drawn.pixels, x, y)
    assert clearance >= MIN_START_CLEARANCE_M, f"{drawn.name}: start clearance {clearance:.3f} m"
    Image.fromarray(drawn.pixels, mode="L").save(out_dir / f"{drawn.name}.png", optimize=True)
    (out_dir / f"{drawn.name}.yaml").write_text(yaml_text(drawn), encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for drawn in all_worlds():
        write(drawn, args.out)
        h, w = drawn.pixels.shape
        print(f"{drawn.name}: {w} x {h} px, start {drawn.start}")


if __name__ == "__main__":
    main()
