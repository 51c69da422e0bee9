"""World loading: bundled worlds, image orientation, YAML fields, automatic start, bad input."""

from __future__ import annotations

import io
import math
import struct
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from backend.sim.world import (
    MAX_IMAGE_BYTES,
    MAX_IMAGE_SIDE_PX,
    ImageRule,
    World,
    WorldError,
    load_world,
    read_map_yaml,
    world_from_image,
    world_to_png,
    world_to_yaml,
)
from backend.slam.pose import Pose

REPO = Path(__file__).resolve().parents[3]
SIM_WORLDS = REPO / "sim_worlds"
ROBOT_RADIUS_M = 0.07

# name: (cols, rows) in pixels
BUNDLED = {
    "arena": (126, 96),
    "labyrinth": (243, 195),
    "loops": (306, 306),
    "office": (400, 300),
    "hexagon": (270, 270),
    "large_maze": (851, 639),
    "narrow_maze": (293, 235),
}


# --- helpers ------------------------------------------------------------------------------------


def room(cols: int, rows: int, wall_px: int = 3) -> np.ndarray:
    """Grey pixels of an empty walled room: 0 = wall, 255 = floor."""
    pixels = np.zeros((rows, cols), dtype=np.uint8)
    pixels[wall_px:-wall_px, wall_px:-wall_px] = 255
    return pixels


def encode(pixels: np.ndarray, fmt: str = "PNG", **save_args: object) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format=fmt, **save_args)
    return buffer.getvalue()


def png_header_only(width: int, height: int) -> bytes:
    """A PNG that claims a size but carries no pixel data: enough for Pillow's header checks."""

    def chunk(kind: bytes, payload: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + payload))
        return struct.pack(">I", len(payload)) + kind + payload + crc

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b""))
        + chunk(b"IEND", b"")
    )


def write_world(tmp_path: Path, pixels: np.ndarray, yaml_text: str, image: str = "w.png") -> Path:
    image_path = tmp_path / image
    image_path.parent.mkdir(parents=True, exist_ok=True)
    image_path.write_bytes(encode(pixels))
    yaml_path = tmp_path / "w.yaml"
    yaml_path.write_text(yaml_text, encoding="utf-8")
    return yaml_path


GOOD_YAML = """\
image: w.png
resolution: 0.01
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
start: [0.5, 0.4, 0.0]
"""


def error_of(yaml_text: str, tmp_path: Path, pixels: np.ndarray | None = None) -> str:
    """Load a world from YAML text (image: a 100x80 room) and return the WorldError message."""
    path = write_world(tmp_path, room(100, 80) if pixels is None else pixels, yaml_text)
    with pytest.raises(WorldError) as info:
        load_world(path)
    return str(info.value)


# --- bundled worlds -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_world_loads_with_its_size_and_a_free_start(name: str) -> None:
    world = load_world(SIM_WORLDS / f"{name}.yaml")
    cols, rows = BUNDLED[name]
    assert world.name == name
    assert (world.cols, world.rows) == (cols, rows)
    assert world.resolution_m == 0.01
    assert world.origin == (0.0, 0.0)
    assert world.width_m == pytest.approx(cols * 0.01)
    assert world.occupied.dtype == bool
    # A solid border all round, so nothing leaves the image.
    for edge in (
        world.occupied[0],
        world.occupied[-1],
        world.occupied[:, 0],
        world.occupied[:, -1],
    ):
        assert edge.all()
    assert not world.is_wall(world.start.x, world.start.y)
    assert world.clearance_m(world.start.x, world.start.y) >= 0.12


def clearance_map_m(world: World) -> np.ndarray:
    """Each cell's distance to the nearest wall cell's edge (exact along rows and columns)."""
    free = np.pad(~world.occupied, 1)
    return ((ndimage.distance_transform_edt(free) - 0.5) * world.resolution_m)[1:-1, 1:-1]


def longest_run_px(mask: np.ndarray) -> int:
    """The longest run of True along any row of ``mask``."""
    best = 0
    for line in mask:
        edges = np.flatnonzero(np.diff(np.concatenate(([0], line.astype(np.int8), [0]))))
        if edges.size:
            best = max(best, int((edges[1::2] - edges[::2]).max()))
    return best


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_world_is_one_space_the_robot_can_roam(name: str) -> None:
    """Every spot with room for the robot (plus 5 cm) is reachable from the start: doorways
    and corridors are wide enough, and there are no sealed pockets."""
    world = load_world(SIM_WORLDS / f"{name}.yaml")
    clearance_m = clearance_map_m(world)
    roomy = ~world.occupied & (clearance_m >= ROBOT_RADIUS_M + 0.05)
    labels, count = ndimage.label(roomy)
    row, col = world.cell_of(world.start.x, world.start.y)
    assert count == 1
    assert labels[int(row), int(col)] == 1


def test_bundled_yaml_start_matches_the_loaded_start() -> None:
    world = load_world(SIM_WORLDS / "labyrinth.yaml")
    assert world.start[:2] == (0.255, 0.255)
    assert world.start.theta == pytest.approx(math.pi / 2, abs=1e-6)


def test_arena_is_about_1_2_by_0_9_m_inside() -> None:
    world = load_world(SIM_WORLDS / "arena.yaml")
    free_rows, free_cols = np.nonzero(~world.occupied)
    assert (free_cols.max() - free_cols.min() + 1) * world.resolution_m == pytest.approx(1.2)
    assert (free_rows.max() - free_rows.min() + 1) * world.resolution_m == pytest.approx(0.9)
    assert world.occupied[3:-3, 3:-3].sum() == 0  # no obstacles


def test_large_maze_is_large_with_straight_corridors_over_5_m() -> None:
    world = load_world(SIM_WORLDS / "large_maze.yaml")
    assert world.width_m >= 8.0 and world.height_m >= 6.0
    fits = ~world.occupied & (clearance_map_m(world) >= ROBOT_RADIUS_M)
    # The robot's centre can drive this far in a straight line along a row or a column.
    assert longest_run_px(fits) * world.resolution_m >= 5.0
    assert longest_run_px(fits.T) * world.resolution_m >= 5.0


def test_narrow_maze_has_no_room_wider_than_two_robots() -> None:
    """Corridors under twice the robot's diameter: a 28 cm corridor leaves 14 cm of
    clearance in its middle, a little more where corridors meet; a 35 cm one 17.5 cm."""
    world = load_world(SIM_WORLDS / "narrow_maze.yaml")
    clearance_m = clearance_map_m(world)
    assert clearance_m.max() < 2 * ROBOT_RADIUS_M + 0.03
    assert (clearance_m >= ROBOT_RADIUS_M + 0.05).any()  # yet the robot fits, with 5 cm spare


def test_generator_rewrites_the_same_worlds(tmp_path: Path) -> None:
    subprocess.run(
        [sys.executable, str(SIM_WORLDS / "generate.py"), "--out", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    for name in BUNDLED:
        fresh = (tmp_path / f"{name}.yaml").read_text(encoding="utf-8")
        assert fresh == (SIM_WORLDS / f"{name}.yaml").read_text(encoding="utf-8")
        fresh_px = np.asarray(Image.open(tmp_path / f"{name}.png"))
        assert np.array_equal(fresh_px, np.asarray(Image.open(SIM_WORLDS / f"{name}.png")))


# --- cells and orientation ----------------------------------------------------------------------


def test_cell_of_and_center_of_round_trip() -> None:
    world = World(np.zeros((7, 11), dtype=bool), 0.05, (-1.0, 2.0), Pose(0.0, 0.0, 0.0))
    rows, cols = np.meshgrid(np.arange(7), np.arange(11), indexing="ij")
    x, y = world.center_of(rows, cols)
    back_rows, back_cols = world.cell_of(x, y)
    assert np.array_equal(back_rows, rows)
    assert np.array_equal(back_cols, cols)
    # The lower-left pixel's lower-left corner is the origin.
    assert world.cell_of(-1.0 + 1e-9, 2.0 + 1e-9) == (6, 0)
    assert world.center_of(6, 0) == (pytest.approx(-0.975), pytest.approx(2.025))


def test_top_left_pixel_of_the_image_is_high_y_low_x() -> None:
    pixels = np.full((30, 40), 255, dtype=np.uint8)
    pixels[0:3, 0:3] = 0  # a wall at the image's top-left
    world = world_from_image(
        encode(pixels), resolution_m=0.01, origin=(1.0, -2.0), start=Pose(1.2, -1.85, 0.0)
    )
    assert world.occupied[0, 0]
    assert world.is_wall(1.015, -2.0 + 0.285)  # top-left: low x, high y
    assert not world.is_wall(1.015, -2.0 + 0.015)  # bottom-left is floor
    assert not world.is_wall(1.385, -2.0 + 0.285)  # top-right is floor
    assert world.is_wall(0.99, -1.9)  # outside the image is solid


def test_clearance_is_the_distance_to_the_nearest_wall_edge() -> None:
    world = load_world(SIM_WORLDS / "arena.yaml")
    assert world.clearance_m(0.63, 0.48, search_m=1.0) == pytest.approx(0.45)
    assert world.clearance_m(0.10, 0.48) == pytest.approx(0.07)
    assert world.clearance_m(0.10, 0.10) == pytest.approx(0.07)
    assert world.clearance_m(0.63, 0.48) == pytest.approx(0.45)  # within the default search
    assert world.clearance_m(0.63, 0.48, search_m=0.2) == pytest.approx(0.2)  # capped
    assert world.clearance_m(0.01, 0.48) == 0.0  # in the wall


# --- YAML fields --------------------------------------------------------------------------------


def test_yaml_fields_are_read(tmp_path: Path) -> None:
    yaml_text = GOOD_YAML.replace("resolution: 0.01", "resolution: 0.02").replace(
        "[0.0, 0.0, 0.0]", "[-1.0, 0.5, 0.0]"
    )
    world = load_world(write_world(tmp_path, room(100, 80), yaml_text.replace("0.5, 0.4", "0, 1")))
    assert world.resolution_m == 0.02
    assert world.origin == (-1.0, 0.5)
    assert world.width_m == pytest.approx(2.0)
    assert world.start == Pose(0.0, 1.0, 0.0)
    assert world.name == "w"


def test_negate_makes_light_pixels_walls(tmp_path: Path) -> None:
    inverted = 255 - room(100, 80)  # white walls on black
    world = load_world(write_world(tmp_path, inverted, GOOD_YAML.replace("negate: 0", "negate: 1")))
    assert world.occupied[0, 0]
    assert not world.occupied[40, 50]
    assert world.occupied.sum() == 100 * 80 - 94 * 74
    message = error_of(GOOD_YAML, tmp_path, inverted)  # without negate the floor is all wall
    assert "inside a wall" in message


def test_grey_between_the_thresholds_is_unknown_and_the_simulator_makes_it_wall(
    tmp_path: Path,
) -> None:
    """map_server's trinary rule: occupied above occupied_thresh, free below free_thresh,
    unknown between; only free pixels are floor, so free_thresh decides the walls."""
    pixels = room(100, 80)
    pixels[10:20, 60:90] = 128  # occupancy (255 - 128) / 255 = 0.498: unknown by default
    pixels[30:40, 60:90] = 210  # occupancy 0.176: free by default
    default = load_world(write_world(tmp_path, pixels, GOOD_YAML))
    assert default.occupied[10:20, 60:90].all()
    assert not default.occupied[30:40, 60:90].any()
    loose = GOOD_YAML.replace("free_thresh: 0.196", "free_thresh: 0.5")
    lenient = load_world(write_world(tmp_path, pixels, loose))
    assert not lenient.occupied[10:20, 60:90].any()  # 0.498 < 0.5: floor
    assert lenient.occupied.sum() == default.occupied.sum() - 300
    strict = GOOD_YAML.replace("free_thresh: 0.196", "free_thresh: 0.1")
    assert load_world(write_world(tmp_path, pixels, strict)).occupied[30:40, 60:90].all()
    # occupied_thresh tells occupied from unknown, which are both wall: no change here
    other = GOOD_YAML.replace("occupied_thresh: 0.65", "occupied_thresh: 0.3")
    assert np.array_equal(
        load_world(write_world(tmp_path, pixels, other)).occupied, default.occupied
    )


def test_map_server_trinary_pgm_has_its_unknown_as_wall() -> None:
    """Our own map.pgm (0 occupied, 254 free, 205 unknown) and a ROS map: the unknown
    outside of the mapped room is wall, so the robot stays where the map knows the floor."""
    pixels = np.full((80, 120), 205, dtype=np.uint8)  # unknown everywhere
    pixels[10:70, 10:110] = 0
    pixels[13:67, 13:107] = 254
    world = world_from_image(encode(pixels, "PPM"))
    assert np.array_equal(world.occupied, pixels != 254)
    assert world.rule == ImageRule()


def test_image_path_is_relative_to_the_yaml_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_world(
        tmp_path, room(100, 80), GOOD_YAML.replace("w.png", "img/w.png"), "img/w.png"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert load_world(path).cols == 100
    absolute = GOOD_YAML.replace("w.png", str(tmp_path / "img" / "w.png"))
    (elsewhere / "abs.yaml").write_text(absolute, encoding="utf-8")
    assert load_world("abs.yaml").rows == 80


def test_optional_fields_take_ros_defaults(tmp_path: Path) -> None:
    minimal = "image: w.png\nresolution: 0.01\norigin: [0, 0, 0]\nstart: [0.5, 0.4, 1.0]\n"
    world = load_world(write_world(tmp_path, room(100, 80), minimal))
    assert world.start == Pose(0.5, 0.4, 1.0)
    assert world.occupied.sum() == 100 * 80 - 94 * 74


@pytest.mark.parametrize("field", ["image", "resolution", "origin"])
def test_missing_yaml_field_is_named(tmp_path: Path, field: str) -> None:
    yaml_text = "".join(
        line for line in GOOD_YAML.splitlines(keepends=True) if not line.startswith(field)
    )
    message = error_of(yaml_text, tmp_path)
    assert f"YAML field {field} is missing" in message
    assert str(tmp_path / "w.yaml") in message


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("resolution: 0.01", "resolution: '0.01'", "YAML field resolution"),
        ("resolution: 0.01", "resolution: true", "YAML field resolution"),
        (
            "resolution: 0.01",
            "resolution: -0.01",
            "YAML field resolution must be between 0.001 and 1",
        ),
        ("resolution: 0.01", "resolution: .nan", "YAML field resolution"),
        ("image: w.png", "image: 42", "YAML field image"),
        ("origin: [0.0, 0.0, 0.0]", "origin: [0.0, 0.0]", "YAML field origin"),
        ("origin: [0.0, 0.0, 0.0]", "origin: zero", "YAML field origin"),
        ("negate: 0", "negate: 2", "YAML field negate"),
        ("occupied_thresh: 0.65", "occupied_thresh: high", "YAML field occupied_thresh"),
        ("occupied_thresh: 0.65", "occupied_thresh: 1.5", "occupied_thresh"),
        (
            "free_thresh: 0.196",
            "free_thresh: 0.9",
            "YAML field free_thresh 0.9 is not below occupied_thresh",
        ),
        ("free_thresh: 0.196", "free_thresh: 0.65", "free_thresh 0.65 is not below"),
        ("free_thresh: 0.196", "free_thresh: -0.1", "YAML field free_thresh must be"),
        ("start: [0.5, 0.4, 0.0]", "start: [0.5, 0.4]", "YAML field start"),
        ("start: [0.5, 0.4, 0.0]", "start: [0.5, 0.4, north]", "YAML field start"),
        ("negate: 0", "negate: 0\nmode: raw", "YAML field mode"),
    ],
)
def test_wrong_yaml_field_is_named(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert old in GOOD_YAML
    assert expected in error_of(GOOD_YAML.replace(old, new), tmp_path)


def test_rotated_origin_is_refused(tmp_path: Path) -> None:
    message = error_of(GOOD_YAML.replace("[0.0, 0.0, 0.0]", "[0.0, 0.0, 0.3]"), tmp_path)
    assert "YAML field origin" in message
    assert "rotated maps are not supported" in message


def test_yaml_that_is_not_a_world_is_refused(tmp_path: Path) -> None:
    assert "not valid YAML" in error_of("image: [unclosed\n", tmp_path)
    assert "must be a mapping" in error_of("- just\n- a list\n", tmp_path)
    with pytest.raises(WorldError, match="not found"):
        load_world(tmp_path / "nowhere.yaml")


def test_missing_image_file_is_named(tmp_path: Path) -> None:
    message = error_of(GOOD_YAML.replace("w.png", "gone.png"), tmp_path)
    assert "YAML field image" in message
    assert "gone.png not found" in message


def test_image_errors_from_yaml_name_the_image(tmp_path: Path) -> None:
    message = error_of(GOOD_YAML, tmp_path, np.zeros((80, 100), dtype=np.uint8))
    assert "w.png: image is all black" in message


# --- start pose ---------------------------------------------------------------------------------


def test_start_inside_a_wall_is_refused(tmp_path: Path) -> None:
    message = error_of(GOOD_YAML.replace("[0.5, 0.4, 0.0]", "[0.015, 0.4, 0.0]"), tmp_path)
    assert "start pose (0.015, 0.400) is inside a wall" in message


def test_start_too_close_to_a_wall_for_the_robot_is_refused(tmp_path: Path) -> None:
    # 0.08 m is 5 cm from the wall's edge at 0.03 m; the robot's radius is 7 cm.
    message = error_of(GOOD_YAML.replace("[0.5, 0.4, 0.0]", "[0.08, 0.4, 0.0]"), tmp_path)
    assert "too close to a wall" in message
    assert "5.0 cm" in message
    assert "7.0 cm" in message
    ok = load_world(write_world(tmp_path, room(100, 80), GOOD_YAML.replace("0.5, 0.4", "0.1, 0.4")))
    assert ok.start.x == 0.1  # exactly 7 cm of clearance fits


def test_start_outside_the_image_is_refused(tmp_path: Path) -> None:
    message = error_of(GOOD_YAML.replace("[0.5, 0.4, 0.0]", "[50, 40, 0.0]"), tmp_path)
    assert "outside the image" in message
    assert "not pixels" in message


def test_start_from_code_is_checked_too() -> None:
    with pytest.raises(WorldError, match="inside a wall"):
        world_from_image(encode(room(100, 80)), start=Pose(0.0, 0.0, 0.0))


def test_start_heading_is_wrapped_and_walls_are_read_only() -> None:
    world = world_from_image(encode(room(100, 80)), start=Pose(0.5, 0.4, 3 * math.pi / 2))
    assert world.start.theta == pytest.approx(-math.pi / 2)
    with pytest.raises(ValueError):
        world.occupied[40, 50] = True


# --- automatic start ----------------------------------------------------------------------------


def test_yaml_without_start_gets_an_automatic_start(tmp_path: Path) -> None:
    no_start = GOOD_YAML.replace("start: [0.5, 0.4, 0.0]\n", "")
    world = load_world(write_world(tmp_path, room(100, 80), no_start))
    # The middle of the 0.94 x 0.74 m floor (x 0.03..0.97, y 0.03..0.77).
    assert world.start.x == pytest.approx(0.5, abs=0.011)
    assert world.start.y == pytest.approx(0.4, abs=0.011)
    assert world.clearance_m(world.start.x, world.start.y) >= 0.36
    # The most open heading of a room wider than it is deep is along x.
    assert abs(math.cos(world.start.theta)) > 0.7


def test_automatic_start_picks_the_largest_region_over_the_roomiest_spot() -> None:
    pixels = np.zeros((60, 260), dtype=np.uint8)
    pixels[3:31, 3:203] = 255  # a long room 2.0 x 0.28 m (5600 px), 14 cm of clearance
    pixels[3:57, 206:257] = 255  # a square room 0.51 x 0.54 m (2754 px), 25 cm of clearance
    world = world_from_image(encode(pixels))
    row, col = world.cell_of(world.start.x, world.start.y)
    assert 3 <= int(col) < 203
    assert 3 <= int(row) < 31
    assert world.start.x == pytest.approx(1.03, abs=0.011)  # the middle of the long room
    assert world.clearance_m(world.start.x, world.start.y) >= 0.135
    assert abs(math.cos(world.start.theta)) == pytest.approx(1.0)  # facing along it


def test_automatic_start_skips_a_large_region_too_narrow_for_the_robot() -> None:
    pixels = np.zeros((200, 300), dtype=np.uint8)
    for top in range(3, 195, 13):  # 10 px slits, 0.1 m: no room for a 7 cm radius
        pixels[top : top + 10, 3:200] = 255
    pixels[3:197, 3:13] = 255  # joined into one big comb-shaped region
    pixels[50:100, 230:280] = 255  # a small 0.5 x 0.5 m room
    world = world_from_image(encode(pixels))
    row, col = world.cell_of(world.start.x, world.start.y)
    assert 50 <= int(row) < 100
    assert 230 <= int(col) < 280


def assert_faces_free_space_along_an_axis(world: World, ahead_m: float = 0.15) -> None:
    """The start's heading is a multiple of 90 degrees and the robot can drive ``ahead_m``."""
    quarter_turns = world.start.theta / (math.pi / 2)
    assert quarter_turns == pytest.approx(round(quarter_turns), abs=1e-9)
    for distance_m in np.arange(0.0, ahead_m + 1e-9, 0.01):
        x = world.start.x + distance_m * math.cos(world.start.theta)
        y = world.start.y + distance_m * math.sin(world.start.theta)
        assert world.clearance_m(x, y) >= ROBOT_RADIUS_M, f"blocked {distance_m:.2f} m ahead"


def test_automatic_start_in_a_square_room_faces_along_an_axis() -> None:
    """The map frame is the robot's first pose, so an oblique start (a square room's longest
    ray is its diagonal) would save the map rotated against the image."""
    world = world_from_image(encode(room(100, 100)))
    assert_faces_free_space_along_an_axis(world)


@pytest.mark.parametrize(
    ("quarter_turns", "expected"),
    [(0, math.pi / 2), (1, math.pi), (2, -math.pi / 2), (3, 0.0)],
)
def test_automatic_start_faces_the_axis_with_the_most_room(
    quarter_turns: int, expected: float
) -> None:
    pixels = np.zeros((200, 100), dtype=np.uint8)
    pixels[120:197, 3:97] = 255  # a room 0.94 x 0.77 m at the bottom of the image ...
    pixels[3:120, 35:65] = 255  # ... with a 30 cm corridor leaving it upwards, 1.17 m long
    world = world_from_image(encode(np.rot90(pixels, quarter_turns).copy()))
    assert world.start.theta == pytest.approx(expected)
    assert_faces_free_space_along_an_axis(world, ahead_m=0.5)


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_automatic_start_in_every_bundled_image_faces_free_space_along_an_axis(
    name: str,
) -> None:
    world = world_from_image((SIM_WORLDS / f"{name}.png").read_bytes())
    assert_faces_free_space_along_an_axis(world)


def test_no_room_for_the_robot_anywhere_is_refused() -> None:
    pixels = np.zeros((50, 100), dtype=np.uint8)
    pixels[20:30, 3:97] = 255  # a 10 cm corridor
    with pytest.raises(WorldError) as info:
        world_from_image(encode(pixels))
    assert "no free space wide enough for a robot of radius 7 cm" in str(info.value)
    # A smaller robot fits.
    small = world_from_image(encode(pixels), robot_radius_m=0.02)
    assert small.clearance_m(small.start.x, small.start.y) >= 0.02


# --- bad images ---------------------------------------------------------------------------------


def image_error(data: bytes, **kwargs: object) -> str:
    with pytest.raises(WorldError) as info:
        world_from_image(data, **kwargs)  # type: ignore[arg-type]
    return str(info.value)


def test_not_an_image() -> None:
    assert "not an image" in image_error(b"hello, I am a text file\n")


def test_empty_file_and_image_without_pixels() -> None:
    assert "empty" in image_error(b"")
    message = image_error(png_header_only(0, 10))
    assert "no pixels" in message


def test_truncated_image_cannot_be_decoded() -> None:
    noise = np.random.default_rng(1).integers(0, 256, size=(200, 200), dtype=np.uint8)
    data = encode(noise)
    assert "cannot be decoded" in image_error(data[: len(data) // 2])


def test_image_over_4096_pixels_is_refused() -> None:
    pixels = room(5000, 300)
    message = image_error(encode(pixels))
    assert "5000x300 pixels" in message
    assert str(MAX_IMAGE_SIDE_PX) in message


def test_decompression_bomb_is_refused_before_decoding() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no DecompressionBombWarning may escape either
        assert "4096" in image_error(png_header_only(12000, 12000))  # Pillow warns here
        assert "4096" in image_error(png_header_only(40000, 40000))  # Pillow raises here


def test_file_over_10_mb_is_refused_before_decoding() -> None:
    assert "10 MB" in image_error(b"\x89PNG" + bytes(MAX_IMAGE_BYTES))


def test_all_black_image_is_refused() -> None:
    message = image_error(encode(np.zeros((50, 50), dtype=np.uint8)))
    assert "all black" in message
    assert "no free space" in message


def test_all_white_image_is_refused() -> None:
    message = image_error(encode(np.full((50, 50), 255, dtype=np.uint8)))
    assert "no walls" in message


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"resolution_m": 0.0}, "resolution"),
        ({"occupied_thresh": 0.1, "free_thresh": 0.3}, "free_thresh"),
        ({"robot_radius_m": -1.0}, "robot radius"),
    ],
)
def test_bad_parameters_are_refused(kwargs: dict[str, float], expected: str) -> None:
    assert expected in image_error(encode(room(100, 80)), **kwargs)


# --- formats ------------------------------------------------------------------------------------


def test_pgm_decodes_like_png() -> None:
    pixels = room(120, 90)
    pixels[40:50, 50:70] = 0
    reference = world_from_image(encode(pixels))
    pgm = encode(pixels, "PPM")  # Pillow writes greyscale as binary PGM (P5)
    assert pgm.startswith(b"P5")
    assert np.array_equal(world_from_image(pgm).occupied, reference.occupied)


def test_16_bit_pgm_and_png_decode() -> None:
    pixels = room(120, 90).astype(np.uint16) * 257  # 0 / 65535
    reference = world_from_image(encode(room(120, 90)))
    header = b"P5 120 90 65535\n"
    pgm16 = header + pixels.astype(">u2").tobytes()
    assert np.array_equal(world_from_image(pgm16).occupied, reference.occupied)
    assert np.array_equal(world_from_image(encode(pixels)).occupied, reference.occupied)


def test_jpg_decodes_with_walls_where_they_were_drawn(tmp_path: Path) -> None:
    pixels = room(120, 90)
    pixels[40:50, 50:70] = 0
    rgb = np.repeat(pixels[..., None], 3, axis=2)
    jpg_path = tmp_path / "maze.jpg"
    Image.fromarray(rgb).save(jpg_path, quality=75)
    world = world_from_image(jpg_path.read_bytes())
    truth = pixels == 0
    assert (world.occupied == truth).mean() > 0.99
    assert world.occupied[45, 60]
    assert not world.occupied[20, 20]


def test_transparent_pixels_are_free() -> None:
    rgba = np.zeros((90, 120, 4), dtype=np.uint8)  # black everywhere ...
    rgba[:3, :, 3] = rgba[-3:, :, 3] = rgba[:, :3, 3] = rgba[:, -3:, 3] = 255  # opaque border
    world = world_from_image(encode(rgba))
    assert np.array_equal(world.occupied, room(120, 90) == 0)


def test_colour_image_uses_its_brightness() -> None:
    rgb = np.full((90, 120, 3), 255, dtype=np.uint8)
    rgb[:3], rgb[-3:], rgb[:, :3], rgb[:, -3:] = (0, 0, 90), (0, 0, 90), (0, 0, 90), (0, 0, 90)
    rgb[40:50, 50:70] = (255, 255, 0)  # yellow is light: floor
    world = world_from_image(encode(rgb))
    assert np.array_equal(world.occupied, room(120, 90) == 0)


# --- saving -------------------------------------------------------------------------------------


def test_world_saved_as_png_and_yaml_loads_back(tmp_path: Path) -> None:
    original = world_from_image(
        encode(room(100, 80)), name="upload", resolution_m=0.02, origin=(-0.5, 1.0)
    )
    (tmp_path / "upload.png").write_bytes(world_to_png(original))
    (tmp_path / "upload.yaml").write_text(world_to_yaml(original, "upload.png"), encoding="utf-8")
    loaded = load_world(tmp_path / "upload.yaml")
    assert np.array_equal(loaded.occupied, original.occupied)
    assert loaded.resolution_m == original.resolution_m
    assert loaded.origin == original.origin
    assert loaded.start == pytest.approx(original.start, abs=1e-6)
    assert loaded.name == "upload"


def test_a_large_image_gets_its_start_from_blocks_of_pixels_where_the_robot_fits() -> None:
    """Above AUTO_START_MAX_SIDE_PX the start is searched on blocks (memory); the robot must
    still fit there, and the start must be the middle of the one wide room."""
    pixels = np.zeros((600, 2500), dtype=np.uint8)  # all wall but one room
    pixels[100:500, 200:2300] = 255
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, "PNG")
    world = world_from_image(buffer.getvalue(), resolution_m=0.01)
    assert 2.0 <= world.start.x <= 23.0 and 1.0 <= world.start.y <= 5.0
    assert world.clearance_m(world.start.x, world.start.y, search_m=2.0) >= 1.9  # mid-room
    assert abs(world.start.x - 12.5) < 0.5 and abs(world.start.y - 3.0) < 0.1


# --- map_server's rule: negate, thresholds, the inverted hint -----------------------------------


def test_read_map_yaml_checks_the_fields_it_has_and_leaves_the_rest_none() -> None:
    spec = read_map_yaml("resolution: 0.05\nnegate: 1\nfree_thresh: 0.25\nmode: scale\n")
    assert spec.image is None and spec.origin is None and spec.start is None
    assert spec.resolution_m == 0.05
    assert spec.rule == ImageRule(negate=True, occupied_thresh=0.65, free_thresh=0.25, mode="scale")
    full = read_map_yaml(GOOD_YAML)
    assert (full.image, full.origin, full.start) == ("w.png", (0.0, 0.0), Pose(0.5, 0.4, 0.0))
    assert full.rule == ImageRule() and full.source_rule is None
    for text, words in [
        ("resolution: [unclosed", "not valid YAML"),
        ("- a\n- list\n", "must be a mapping"),
        (
            "occupied_thresh: 0.3\nfree_thresh: 0.3\n",
            "free_thresh 0.3 is not below occupied_thresh",
        ),
        ("occupied_thresh: 1.2\n", "YAML field occupied_thresh must be a probability"),
        ("negate: yes please\n", "YAML field negate should be 0 or 1"),
        ("mode: raw\n", "YAML field mode is 'raw'"),
        ("origin: [0, 0, 1]\n", "rotated maps are not supported"),
    ]:
        with pytest.raises(WorldError, match=words):
            read_map_yaml(text)


def test_mode_scale_gives_the_same_walls_as_trinary(tmp_path: Path) -> None:
    """In scale mode map_server makes the grey pixels partly occupied; the simulator has
    no partial walls, so they are wall as in trinary mode."""
    pixels = room(100, 80)
    pixels[10:20, 60:90] = 128
    trinary = load_world(write_world(tmp_path, pixels, GOOD_YAML))
    scale = load_world(write_world(tmp_path, pixels, GOOD_YAML + "mode: scale\n"))
    assert np.array_equal(trinary.occupied, scale.occupied)
    assert scale.rule.mode == "scale"


def test_bundled_worlds_have_the_walls_of_the_old_rule_and_map_servers_defaults() -> None:
    """Their images are black and white: wall where occupancy > occupied_thresh (the rule
    before unknown pixels became wall) and wall where it is not below free_thresh agree."""
    for name in BUNDLED:
        world = load_world(SIM_WORLDS / f"{name}.yaml")
        grey = np.asarray(Image.open(SIM_WORLDS / f"{name}.png").convert("L"))
        assert np.array_equal(world.occupied, (255 - grey) / 255 > 0.65), name
        assert world.rule == ImageRule(), name


def inverted_room(cols: int = 100, rows: int = 80) -> bytes:
    """White walls on black: the thin walls are the only light pixels."""
    return encode(255 - room(cols, rows))


def test_an_inverted_image_is_said_to_look_inverted() -> None:
    message = image_error(inverted_room())
    assert "no free space wide enough" in message
    assert "it looks inverted: white walls on black? upload with negate" in message
    world = world_from_image(inverted_room(), negate=True)
    assert np.array_equal(world.occupied, room(100, 80) == 0)
    assert world.rule.negate
    # and the other way round: a normal image uploaded with negate
    assert "upload without negate" in image_error(encode(room(100, 80)), negate=True)


def test_an_inverted_image_with_a_start_on_its_dark_floor_is_said_to_look_inverted() -> None:
    message = image_error(inverted_room(), start=Pose(0.5, 0.4, 0.0))
    assert "inside a wall" in message and "looks inverted" in message


def test_no_inverted_hint_where_inverting_would_not_help() -> None:
    narrow = room(100, 80)
    narrow[:, 12:88:8] = 0  # corridors 7 px wide: too narrow either way round
    message = image_error(encode(narrow))
    assert "no free space wide enough" in message
    assert "inverted" not in message
    assert "inverted" not in image_error(encode(np.zeros((50, 50), dtype=np.uint8)))


def test_a_grey_photo_is_told_to_raise_free_thresh() -> None:
    paper = np.full((80, 100), 170, dtype=np.uint8)  # occupancy 0.33: unknown, so wall
    paper[:3], paper[-3:], paper[:, :3], paper[:, -3:] = 20, 20, 20, 20
    message = image_error(encode(paper))
    assert "all black (no free space)" in message
    assert "raise free_thresh" in message
    world = world_from_image(encode(paper), free_thresh=0.4)
    assert np.array_equal(world.occupied, room(100, 80) == 0)


def test_a_saved_world_keeps_the_rule_its_image_was_read_with(tmp_path: Path) -> None:
    original = world_from_image(inverted_room(), negate=True, occupied_thresh=0.7, free_thresh=0.3)
    (tmp_path / "up.png").write_bytes(world_to_png(original))
    text = world_to_yaml(original, "up.png")
    assert "negate: 0" in text  # the saved PNG is black on white
    (tmp_path / "up.yaml").write_text(text, encoding="utf-8")
    loaded = load_world(tmp_path / "up.yaml")
    assert np.array_equal(loaded.occupied, original.occupied)
    assert loaded.rule == ImageRule(negate=True, occupied_thresh=0.7, free_thresh=0.3)
