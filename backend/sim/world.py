"""A simulated world: an occupancy image with its ROS map_server placement and a start pose.

Images are rows-down, the world is y-up (REP 103). Cell (row, col) covers the
square whose lower-left corner is at
``origin + (col * resolution, (rows - 1 - row) * resolution)``.

Worlds come from a ROS map_server YAML plus our ``start: [x, y, theta]``
(:func:`load_world`, :func:`read_map_yaml`) or from a bare uploaded image
(:func:`world_from_image`). The walls follow map_server's rule (:class:`ImageRule`):
occupancy p = (255 - v) / 255 (v / 255 with ``negate``); free floor where
p < ``free_thresh``; everything else, occupied (p > ``occupied_thresh``) and unknown
alike, is wall: the robot drives only where the image says the floor is free.
Everything a user can get wrong raises :class:`WorldError` with a message that
says what was wrong and what to do, because those messages reach the dashboard.
"""

from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from PIL import Image, ImageOps, UnidentifiedImageError
from scipy import ndimage

from backend.slam.pose import Pose, wrap_angle

BUNDLED_WORLDS_DIR = Path(__file__).resolve().parents[2] / "sim_worlds"
"""The labyrinths that ship with the project, each an image and its YAML."""

MAX_IMAGE_SIDE_PX = 4096
"""Largest accepted image side; keeps the occupancy grid and its distance transform small."""
MAX_IMAGE_BYTES = 10 * 1024 * 1024
"""Largest accepted image file, checked before decoding."""
MAX_YAML_BYTES = 64 * 1024
"""A world YAML is a dozen lines; anything larger is not one."""
DEFAULT_RESOLUTION_M = 0.01
# A pixel between a millimetre and a metre: finer or coarser is a typo (or an attack on the
# arithmetic: 1e300 m per pixel overflows every distance), never an EV3 maze.
MIN_RESOLUTION_M = 0.001
MAX_RESOLUTION_M = 1.0
MAX_ORIGIN_M = 10_000.0  # the lower-left corner's distance from the map frame's origin
"""Metres per pixel for an image uploaded without YAML (EV3 scale: 1 px = 1 cm)."""
DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
MODES = ("trinary", "scale")  # map_server's modes that make sense for walls; raw does not
DEFAULT_ROBOT_RADIUS_M = 0.07
AUTO_START_MARGIN_M = 0.02
AUTO_START_MAX_SIDE_PX = 1024  # larger images are searched for a start on blocks of pixels
"""Clearance the automatic start pose keeps beyond the robot's radius."""

_AXIS_HEADINGS = (0.0, math.pi / 2, math.pi, -math.pi / 2)
"""Headings the automatic start may take: along the image's axes (+x, +y, -x, -y)."""


class WorldError(ValueError):
    """A world image or YAML that cannot be used; the message says what was wrong and what to do."""


@dataclass(frozen=True)
class ImageRule:
    """How grey levels become walls: ROS map_server's ``negate``, thresholds and ``mode``.

    Occupancy p = (255 - v) / 255, or v / 255 with ``negate`` (v the pixel's brightness,
    times its alpha over free space). map_server calls p > ``occupied_thresh`` occupied,
    p < ``free_thresh`` free and the rest unknown (``trinary``) or partly occupied
    (``scale``). The simulator has no unknown space and no partial walls: only free
    pixels are floor, every other pixel is wall, in either mode. So ``free_thresh`` decides
    the walls; ``occupied_thresh`` only tells occupied from unknown (the preview shades them).
    """

    negate: bool = False
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH
    free_thresh: float = DEFAULT_FREE_THRESH
    mode: str = "trinary"

    def check(self, label: str = "") -> None:
        """WorldError naming the field (``label`` before its name, e.g. "YAML field ")."""
        for name, value in (
            ("occupied_thresh", self.occupied_thresh),
            ("free_thresh", self.free_thresh),
        ):
            if not _is_number(value) or not 0.0 <= value <= 1.0:
                raise WorldError(
                    f"{label}{name} must be a probability between 0 and 1 (map_server's "
                    f"default is {_DEFAULTS[name]:g}), got {value!r}"
                )
        if self.free_thresh >= self.occupied_thresh:
            raise WorldError(
                f"{label}free_thresh {self.free_thresh:g} is not below occupied_thresh "
                f"{self.occupied_thresh:g} — free_thresh must be the smaller one "
                "(map_server's defaults: 0.196 and 0.65)"
            )
        if self.mode not in MODES:
            raise WorldError(
                f"{label}mode is {self.mode!r}; only trinary and scale are supported — "
                "use mode: trinary (or leave it out)"
            )

    def as_yaml(self) -> dict[str, Any]:
        """The map_server fields, as a YAML file writes them."""
        return {
            "negate": int(self.negate),
            "occupied_thresh": float(self.occupied_thresh),
            "free_thresh": float(self.free_thresh),
            "mode": self.mode,
        }


_DEFAULTS = {"occupied_thresh": DEFAULT_OCCUPIED_THRESH, "free_thresh": DEFAULT_FREE_THRESH}


@dataclass(frozen=True)
class World:
    """Walls as a boolean image (True = wall), placed in the world frame."""

    occupied: np.ndarray  # bool, shape (rows, cols), row 0 is the top of the image
    resolution_m: float  # metres per pixel
    origin: tuple[float, float]  # world position of the lower-left corner of the lower-left pixel
    start: Pose  # where the robot starts, in world coordinates
    name: str = "world"
    # The rule the walls were read with from the image the world was made from (for an
    # uploaded world the user's image, of which the stored PNG is the walls).
    rule: ImageRule = ImageRule()

    @property
    def rows(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def cols(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def width_m(self) -> float:
        return self.cols * self.resolution_m

    @property
    def height_m(self) -> float:
        return self.rows * self.resolution_m

    def cell_of(
        self, x_m: np.ndarray | float, y_m: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return the (row, col) indices of the cells containing world points (may be outside)."""
        col = np.floor((np.asarray(x_m) - self.origin[0]) / self.resolution_m).astype(np.int64)
        row_up = np.floor((np.asarray(y_m) - self.origin[1]) / self.resolution_m).astype(np.int64)
        return self.rows - 1 - row_up, col

    def center_of(
        self, row: np.ndarray | int, col: np.ndarray | int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return the world (x, y) of cell centres."""
        x = self.origin[0] + (np.asarray(col) + 0.5) * self.resolution_m
        y = self.origin[1] + (self.rows - 1 - np.asarray(row) + 0.5) * self.resolution_m
        return x, y

    def is_wall(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> np.ndarray:
        """True where a world point lies in a wall cell or outside the image (the outside is solid)."""
        row, col = self.cell_of(x_m, y_m)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        result = np.ones(np.shape(row), dtype=bool)
        result[inside] = self.occupied[row[inside], col[inside]]
        return result

    def clearance_m(self, x_m: float, y_m: float, search_m: float = 0.5) -> float:
        """Distance from a point to the nearest wall cell's edge (the outside counts as wall).

        Exact for the square cells, so a robot disc of radius r fits at the point
        iff the result is >= r. Capped at ``search_m`` to keep the look-up local;
        0.0 inside a wall.
        """
        if bool(self.is_wall(x_m, y_m)):
            return 0.0
        res = self.resolution_m
        reach = math.ceil(search_m / res) + 1
        row0, col0 = (int(v) for v in self.cell_of(x_m, y_m))
        rows = np.arange(row0 - reach, row0 + reach + 1)
        cols = np.arange(col0 - reach, col0 + reach + 1)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        inside = (rr >= 0) & (rr < self.rows) & (cc >= 0) & (cc < self.cols)
        wall = np.ones(rr.shape, dtype=bool)
        wall[inside] = self.occupied[rr[inside], cc[inside]]
        if not wall.any():
            return search_m
        x_lo = self.origin[0] + cc[wall] * res
        y_lo = self.origin[1] + (self.rows - 1 - rr[wall]) * res
        return float(min(distance_to_squares_m(x_m, y_m, x_lo, y_lo, res).min(), search_m))


def distance_to_squares_m(
    x_m: float, y_m: float, x_lo: np.ndarray, y_lo: np.ndarray, size_m: float
) -> np.ndarray:
    """Distance from a point to each axis-aligned square with lower-left corner (x_lo, y_lo)
    and side size_m (0 inside): the exact disc-against-wall-cell test of the simulator."""
    dx = np.maximum(np.maximum(x_lo - x_m, x_m - (x_lo + size_m)), 0.0)
    dy = np.maximum(np.maximum(y_lo - y_m, y_m - (y_lo + size_m)), 0.0)
    return np.hypot(dx, dy)


def world_from_image(
    data: bytes,
    *,
    name: str = "world",
    resolution_m: float = DEFAULT_RESOLUTION_M,
    origin: tuple[float, float] = (0.0, 0.0),
    start: Pose | None = None,
    negate: bool = False,
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
    mode: str = "trinary",
    robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M,
) -> World:
    """Build a world from image bytes (PNG, PGM, JPG, anything Pillow reads); dark pixels are walls.

    ROS map_server semantics (:class:`ImageRule`): occupancy p = (255 - v) / 255
    (v / 255 if ``negate``); floor where p < ``free_thresh``, wall everywhere else
    (occupied and unknown pixels alike); transparent pixels are floor. Without
    ``start`` the robot starts where it has the most room in the largest free region.
    An image that leaves the robot no room, but would leave it room read the other way
    round, gets that said: it is probably inverted.
    """
    _check_resolution("resolution", resolution_m)
    _check_origin("origin x", origin[0])
    _check_origin("origin y", origin[1])
    rule = ImageRule(bool(negate), occupied_thresh, free_thresh, mode)
    rule.check()
    _check_number("robot radius", robot_radius_m, positive=True)

    grey, alpha = _decode(data)
    occupied = _walls(grey, alpha, rule)
    del grey, alpha
    occupied.flags.writeable = False  # the World is frozen; so are its walls
    origin_xy = (float(origin[0]), float(origin[1]))

    def roomless(message: str) -> WorldError:
        """The error for an image without room for the robot, with the inverted hint."""
        return WorldError(message + _inverted_hint(data, rule, resolution_m, robot_radius_m))

    dark = "dark" if rule.negate else "light"
    if occupied.all():
        raise roomless(
            f"image is all black (no free space): no pixel is {dark} enough to be floor "
            f"(floor where occupancy < free_thresh {rule.free_thresh:g}, negate "
            f"{int(rule.negate)}){_grey_hint(data, rule)}; "
            "draw the floor in white and the walls in black"
        )
    if not occupied.any():
        raise WorldError(
            f"image has no walls: every pixel is {dark} enough to be floor "
            f"(occupancy < free_thresh {rule.free_thresh:g}, negate {int(rule.negate)}); "
            "a world needs walls — draw them in black on white"
        )

    if start is None:
        world = World(occupied, float(resolution_m), origin_xy, Pose(0.0, 0.0, 0.0), name, rule)
        try:
            start = _auto_start(world, robot_radius_m)
        except WorldError as error:
            raise roomless(str(error)) from None
    else:
        for label, value in zip(("x", "y", "theta"), start, strict=True):
            _check_number(f"start {label}", value)
        start = Pose(float(start[0]), float(start[1]), wrap_angle(float(start[2])))
    world = World(occupied, float(resolution_m), origin_xy, start, name, rule)
    try:
        check_start(world, world.start, robot_radius_m)
    except WorldError as error:
        if "outside the image" in str(error):
            raise
        raise roomless(str(error)) from None
    return world


def _inverted_hint(data: bytes, rule: ImageRule, resolution_m: float, robot_radius_m: float) -> str:
    """ "; it looks inverted: ..." when the image read with the other ``negate`` is mostly
    floor and has room for the robot; else "". Only on the way to an error: it decodes the
    image again rather than keep its grey levels through every upload."""
    try:
        grey, alpha = _decode(data)
    except WorldError:
        return ""
    flipped = _walls(grey, alpha, replace(rule, negate=not rule.negate))
    del grey, alpha
    if not flipped.any() or flipped.mean() > 0.5:  # no walls, or mostly walls: no maze either
        return ""
    try:
        _auto_start(World(flipped, resolution_m, (0.0, 0.0), Pose(0.0, 0.0, 0.0)), robot_radius_m)
    except WorldError:
        return ""
    if rule.negate:
        return (
            "; it looks inverted: black walls on white? with negate light pixels are walls — "
            "upload without negate"
        )
    return (
        "; it looks inverted: white walls on black? upload with negate "
        "(negate: 1 in the YAML, or the form's negate)"
    )


def _grey_hint(data: bytes, rule: ImageRule) -> str:
    """ ", 62 % of the pixels are unknown ..." when many pixels are grey between the
    thresholds (a photo of grey paper): the simulator takes them as wall."""
    try:
        grey, alpha = _decode(data)
    except WorldError:
        return ""
    darkness = grey if rule.negate else 255 - grey
    if alpha is not None:
        darkness = (darkness.astype(np.uint16) * alpha // 255).astype(np.uint8)
    between = (darkness >= rule.free_thresh * 255.0) & (darkness <= rule.occupied_thresh * 255.0)
    share = float(between.mean())
    if share < 0.1:
        return ""
    return (
        f"; {share * 100:.0f} % of the pixels are grey between free_thresh and "
        "occupied_thresh (unknown), which the simulator takes as wall — raise free_thresh "
        "if the floor is grey paper"
    )


def load_world(yaml_path: str | Path, *, robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M) -> World:
    """Load a ROS map_server YAML (plus our ``start: [x, y, theta]``) and the image it names.

    ``image`` is relative to the YAML's folder. ``start`` may be left out for an
    automatic start pose. The world is named after the YAML file.
    """
    path = Path(yaml_path)
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise WorldError(
                f"{path}: the YAML file is {size} bytes; a world YAML is a few lines "
                f"(limit {MAX_YAML_BYTES // 1024} KB) — is this the right file?"
            )
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise WorldError(f"{path}: world YAML not found — check the path") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(f"{path}: cannot read the world YAML ({exc})") from exc
    try:
        return _world_from_map_yaml(read_map_yaml(text), path, robot_radius_m)
    except WorldError as exc:
        raise WorldError(f"{path}: {exc}") from exc


def check_start(world: World, start: Pose, robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M) -> None:
    """Raise WorldError unless a robot disc of ``robot_radius_m`` fits at ``start``."""
    x_lo, y_lo = world.origin
    x_hi, y_hi = x_lo + world.width_m, y_lo + world.height_m
    where = f"start pose ({start.x:.3f}, {start.y:.3f})"
    if not (x_lo <= start.x < x_hi and y_lo <= start.y < y_hi):
        raise WorldError(
            f"{where} is outside the image, which spans x {x_lo:.3f}..{x_hi:.3f} m and "
            f"y {y_lo:.3f}..{y_hi:.3f} m — start is in world coordinates (metres), "
            "not pixels"
        )
    if bool(world.is_wall(start.x, start.y)):
        raise WorldError(f"{where} is inside a wall — move it onto free floor")
    clearance = world.clearance_m(start.x, start.y, search_m=robot_radius_m)
    if clearance < robot_radius_m:
        raise WorldError(
            f"{where} is too close to a wall: {clearance * 100:.1f} cm of clearance, "
            f"the robot needs {robot_radius_m * 100:.1f} cm (its radius) — "
            "move it further from the walls"
        )


def world_to_yaml(world: World, image_name: str) -> str:
    """Return the YAML that :func:`load_world` reads back into ``world`` (with its image saved
    as ``image_name`` by :func:`world_to_png`), e.g. to store an uploaded world.

    The saved image is the walls in black on white, read with map_server's defaults;
    ``source_rule`` keeps the rule the world's own image was read with (``world.rule``)."""
    doc = {
        "image": image_name,
        "resolution": float(world.resolution_m),
        "origin": [float(world.origin[0]), float(world.origin[1]), 0.0],
        **ImageRule().as_yaml(),  # the black-on-white PNG's: 0 is wall, 255 floor
        "start": [round(float(v), 6) for v in world.start],
        "source_rule": world.rule.as_yaml(),
    }
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def world_to_png(world: World) -> bytes:
    """Return the walls as a black-on-white 8-bit PNG (black = wall), the bundled worlds' format."""
    pixels = np.where(world.occupied, np.uint8(0), np.uint8(255))  # bytes, never int64
    buffer = io.BytesIO()
    Image.fromarray(pixels, mode="L").save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


# --- decoding ---------------------------------------------------------------------------------


def _decode(data: bytes) -> tuple[np.ndarray, np.ndarray | None]:
    """Return the image as grey levels and alpha (or None), uint8 0..255, with size checks."""
    if len(data) == 0:
        raise WorldError("the file is empty (0 bytes) — upload a PNG, PGM or JPG image")
    if len(data) > MAX_IMAGE_BYTES:
        raise WorldError(
            f"the file is {len(data) / (1024 * 1024):.1f} MB; the limit is 10 MB — "
            "save it as a black-and-white PNG or scale it down"
        )
    limit = f"the limit is {MAX_IMAGE_SIDE_PX}x{MAX_IMAGE_SIDE_PX}"
    try:
        with warnings.catch_warnings():
            # Pillow warns (and above twice its limit raises) on huge headers; our own
            # side limit below is far stricter, so the warning adds nothing.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(data))
            width, height = image.size
            if width == 0 or height == 0:
                raise WorldError(f"image is empty ({width}x{height} pixels) — it has no pixels")
            if width > MAX_IMAGE_SIDE_PX or height > MAX_IMAGE_SIDE_PX:
                raise WorldError(
                    f"image is {width}x{height} pixels; {limit} — scale it down "
                    "(1 pixel per cm is plenty for an EV3 maze)"
                )
            image.load()
            # Phone photos of a drawn maze: honour the camera's rotation.
            upright = ImageOps.exif_transpose(image)
            if upright is not image:
                image.close()  # its pixels go now, not when the function returns
            return _grey_and_alpha(upright)
    except Image.DecompressionBombError as exc:
        raise WorldError(f"image is too large to decode safely; {limit} — scale it down") from exc
    except UnidentifiedImageError as exc:
        raise WorldError(
            "not an image (the format is not recognised, or the image has no pixels) — "
            "upload a PNG, PGM or JPG image"
        ) from exc
    except (OSError, ValueError, SyntaxError) as exc:
        # WorldError is a ValueError: let ours through, wrap Pillow's decoder errors.
        if isinstance(exc, WorldError):
            raise
        raise WorldError(
            f"the image cannot be decoded ({exc}) — the file may be truncated or damaged; "
            "save it again as PNG"
        ) from exc


def _grey_and_alpha(image: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    """Any Pillow mode as grey levels and alpha, both uint8 0..255 (alpha None when opaque).

    Bytes, not floats: a 4096 x 4096 image is then 16 MB per plane, the size of the walls
    it becomes, where float64 planes took eight times that each."""
    if image.mode.startswith("I"):  # 16/32-bit grey (16-bit PNG, PGM with maxval > 255)
        wide = np.asarray(image)
        grey = np.empty(wide.shape, dtype=np.uint8)
        np.floor_divide(np.clip(wide, 0, 65535), 257, out=grey, casting="unsafe")
        return grey, None
    if image.has_transparency_data:
        la = np.asarray(image.convert("RGBA").convert("LA"))
        return la[..., 0], la[..., 1]
    grey_image = image if image.mode == "L" else image.convert("L")
    if grey_image is not image:
        image.close()  # one plane of pixels at a time: the original goes before the copy
    grey = np.array(grey_image)
    grey_image.close()
    return grey, None


def _walls(grey: np.ndarray, alpha: np.ndarray | None, rule: ImageRule) -> np.ndarray:
    """ROS map_server's rule in integers: occupancy p = (255 - v) / 255 (v / 255 with
    ``negate``), times alpha / 255 over free space; floor where p < ``free_thresh``, and
    wall everywhere else: occupied and unknown pixels alike (see :class:`ImageRule`)."""
    darkness = grey if rule.negate else 255 - grey  # uint8, one plane
    if alpha is None:
        walls = darkness < rule.free_thresh * 255.0  # the floor, inverted in place below
    else:
        # p * 255 * 255 = darkness * alpha, exact in uint16
        walls = darkness.astype(np.uint16) * alpha < rule.free_thresh * 255.0 * 255.0
    np.logical_not(walls, out=walls)
    return walls


# --- YAML -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MapYaml:
    """A world YAML's fields: ROS map_server's plus our ``start``; None where it leaves one out."""

    image: str | None
    resolution_m: float | None
    origin: tuple[float, float] | None
    rule: ImageRule  # map_server's defaults for what it leaves out
    start: Pose | None
    # A stored upload's: the rule its user's image was read with (see world_to_yaml).
    source_rule: ImageRule | None = None


def read_map_yaml(text: str) -> MapYaml:
    """Parse a world YAML and check every field it has, naming the one that is wrong
    ("YAML field resolution should be ..."); a field it leaves out is None (the caller
    decides whether it needs it) or, for negate and the thresholds, map_server's default."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise WorldError(
            f"not valid YAML ({exc}) — a world YAML is lines of `key: value` "
            "(see docs/formats.md, or a bundled one in sim_worlds/)"
        ) from exc
    if not isinstance(doc, dict):
        raise WorldError(
            "a world YAML must be a mapping with the fields image, resolution, origin "
            "(and optionally negate, occupied_thresh, free_thresh, mode, start)"
        )
    image = _field(doc, "image", str, "a file name such as maze.png", None)
    resolution_m = _number_field(doc, "resolution", "metres per pixel, e.g. 0.01", None)
    if resolution_m is not None:
        _check_resolution("YAML field resolution", resolution_m)
    origin: tuple[float, float] | None = None
    if doc.get("origin") is not None:
        x, y, yaw = _vector_field(
            doc, "origin", 3, "[x, y, yaw] of the lower-left pixel, e.g. [0, 0, 0]"
        )
        if abs(yaw) > 1e-9:
            raise WorldError(
                f"YAML field origin has yaw {yaw:g}; rotated maps are not supported — "
                "rotate the image instead and set yaw to 0"
            )
        _check_origin("YAML field origin x", x)
        _check_origin("YAML field origin y", y)
        origin = (x, y)
    start: Pose | None = None
    if doc.get("start") is not None:
        sx, sy, theta = _vector_field(doc, "start", 3, "[x, y, theta] in metres and radians")
        start = Pose(sx, sy, theta)
    rule = _rule_fields(doc, "YAML field ")
    source_rule = None
    if doc.get("source_rule") is not None:
        stored = _field(doc, "source_rule", dict, "a mapping of negate and the thresholds")
        source_rule = _rule_fields(stored, "YAML field source_rule.")
    return MapYaml(image, resolution_m, origin, rule, start, source_rule)


def _rule_fields(doc: dict[str, Any], label: str) -> ImageRule:
    mode = doc.get("mode")
    rule = ImageRule(
        negate=_negate_field(doc, label),
        occupied_thresh=_number_field(
            doc, "occupied_thresh", "0.65", DEFAULT_OCCUPIED_THRESH, label
        ),
        free_thresh=_number_field(doc, "free_thresh", "0.196", DEFAULT_FREE_THRESH, label),
        mode="trinary" if mode is None else mode,
    )
    rule.check(label)
    return rule


def _world_from_map_yaml(spec: MapYaml, path: Path, robot_radius_m: float) -> World:
    """The world a YAML file describes, with the image it names (relative to its folder)."""
    image_field = _required(spec.image, "image", "a file name such as maze.png")
    resolution_m = _required(spec.resolution_m, "resolution", "metres per pixel, e.g. 0.01")
    origin = _required(spec.origin, "origin", "[x, y, yaw] of the lower-left pixel, e.g. [0, 0, 0]")
    image_path = Path(image_field)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        size = image_path.stat().st_size
        if size > MAX_IMAGE_BYTES:
            raise WorldError(
                f"YAML field image: {image_field} is {size / (1024 * 1024):.1f} MB; "
                "the limit is 10 MB — scale it down"
            )
        data = image_path.read_bytes()
    except FileNotFoundError as exc:
        raise WorldError(
            f"YAML field image: {image_field} not found (looked for {image_path}); "
            "the path is relative to the YAML's folder"
        ) from exc
    except OSError as exc:
        raise WorldError(f"YAML field image: cannot read {image_path} ({exc})") from exc
    try:
        world = world_from_image(
            data,
            name=path.stem,
            resolution_m=resolution_m,
            origin=origin,
            start=spec.start,
            negate=spec.rule.negate,
            occupied_thresh=spec.rule.occupied_thresh,
            free_thresh=spec.rule.free_thresh,
            mode=spec.rule.mode,
            robot_radius_m=robot_radius_m,
        )
    except WorldError as exc:
        raise WorldError(f"{image_field}: {exc}") from exc
    return world if spec.source_rule is None else replace(world, rule=spec.source_rule)


_V = TypeVar("_V")


def _required(value: _V | None, key: str, hint: str) -> _V:
    if value is None:
        raise WorldError(f"YAML field {key} is missing — add it ({hint})")
    return value


_MISSING = object()


def _field(doc: dict[str, Any], key: str, kind: type, hint: str, default: Any = _MISSING) -> Any:
    if key not in doc or doc[key] is None:
        if default is not _MISSING:
            return default
        raise WorldError(f"YAML field {key} is missing — add it ({hint})")
    value = doc[key]
    if not isinstance(value, kind):
        raise WorldError(f"YAML field {key} should be {hint}, got {value!r}")
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _number_field(
    doc: dict[str, Any], key: str, hint: str, default: Any = _MISSING, label: str = "YAML field "
) -> Any:
    value = _field(doc, key, object, hint, default)
    if value is None:
        return None
    if not _is_number(value):
        raise WorldError(f"{label}{key} should be a number ({hint}), got {value!r}")
    return float(value)


def _vector_field(doc: dict[str, Any], key: str, length: int, hint: str) -> list[float]:
    value = _field(doc, key, list, hint)
    if len(value) != length or not all(_is_number(v) for v in value):
        raise WorldError(f"YAML field {key} should be {length} numbers {hint}, got {value!r}")
    return [float(v) for v in value]


def _negate_field(doc: dict[str, Any], label: str = "YAML field ") -> bool:
    value = doc.get("negate", 0)
    if value is None:
        return False
    if isinstance(value, bool) or (isinstance(value, int) and value in (0, 1)):
        return bool(value)
    raise WorldError(f"{label}negate should be 0 or 1, got {value!r}")


def _check_number(label: str, value: float, *, positive: bool = False) -> None:
    if not _is_number(value) or (positive and value <= 0):
        kind = "a positive number" if positive else "a finite number"
        raise WorldError(f"{label} must be {kind}, got {value!r}")


def _check_resolution(label: str, value: float) -> None:
    if not _is_number(value) or not MIN_RESOLUTION_M <= value <= MAX_RESOLUTION_M:
        raise WorldError(
            f"{label} must be between {MIN_RESOLUTION_M:g} and {MAX_RESOLUTION_M:g} metres per "
            f"pixel (0.01 is a centimetre), got {value!r}"
        )


def _check_origin(label: str, value: float) -> None:
    if not _is_number(value) or abs(value) > MAX_ORIGIN_M:
        raise WorldError(
            f"{label} must be a number of metres within ±{MAX_ORIGIN_M:g}, got {value!r}"
        )


# --- automatic start pose ---------------------------------------------------------------------


def _auto_start(world: World, robot_radius_m: float) -> Pose:
    """Where the robot starts when the user did not say: see :func:`_roomiest_pose`.

    On an image with more than ``AUTO_START_MAX_SIDE_PX`` pixels a side the search runs on
    blocks of pixels, a block being wall if any of its pixels is: the distance transform
    of a 4096 x 4096 image would hold about 270 MB, sixteen times its walls. A block's
    clearance never exceeds its pixels', so the robot still fits where it is put."""
    factor = max(1, math.ceil(max(world.rows, world.cols) / AUTO_START_MAX_SIDE_PX))
    if factor == 1:
        return _roomiest_pose(world, robot_radius_m)
    rows, cols = -(-world.rows // factor), -(-world.cols // factor)
    # Pad the top rows and the right columns with wall: the lower-left corner (the origin)
    # stays where it is, and the outside of the image is wall anyway.
    padded = np.pad(
        world.occupied,
        ((rows * factor - world.rows, 0), (0, cols * factor - world.cols)),
        constant_values=True,
    )
    blocks = np.asarray(padded.reshape(rows, factor, cols, factor).any(axis=(1, 3)))
    coarse = World(blocks, world.resolution_m * factor, world.origin, world.start, world.name)
    return _roomiest_pose(coarse, robot_radius_m)


def _roomiest_pose(world: World, robot_radius_m: float) -> Pose:
    """The free cell with the most clearance in the largest free region the robot fits in.

    Free regions are 4-connected; the outside of the image counts as wall. Among
    cells tied for the most clearance the one nearest their middle wins, so a
    plain room starts in its centre. The heading is the axis direction with the
    most room ahead (:func:`_most_open_axis_heading`).
    """
    free = np.pad(~world.occupied, 1, constant_values=False)
    # Distance from each cell centre to the nearest wall cell centre, minus half a
    # cell: the distance to that cell's edge (exact along rows and columns). In place and
    # in float32, so that a large image holds few planes of its size at once.
    clearance_m = ndimage.distance_transform_edt(free).astype(np.float32)
    clearance_m -= 0.5
    clearance_m *= world.resolution_m
    clearance_m[~free] = 0.0
    clearance_m = clearance_m[1:-1, 1:-1]
    del free
    needed_m = robot_radius_m + AUTO_START_MARGIN_M
    roomy = clearance_m >= needed_m
    if not roomy.any():
        raise WorldError(
            f"no free space wide enough for a robot of radius {robot_radius_m * 100:.0f} cm "
            f"(it needs {needed_m * 100:.0f} cm of clearance; the widest spot has "
            f"{max(float(clearance_m.max()), 0.0) * 100:.1f} cm at {world.resolution_m:g} m per "
            "pixel) — widen the corridors, or check the resolution"
        )
    labels, _count = ndimage.label(~world.occupied)
    region_sizes = np.bincount(labels.ravel())
    region_sizes[0] = 0  # label 0 is the walls
    usable = np.zeros_like(region_sizes, dtype=bool)
    usable[np.unique(labels[roomy])] = True
    region = int(np.argmax(np.where(usable, region_sizes, -1)))

    in_region = labels == region
    del labels
    best = clearance_m[in_region].max()
    rows, cols = np.nonzero(in_region & (clearance_m >= best - 1e-6))
    middle = np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2)
    row, col = int(rows[middle]), int(cols[middle])
    x, y = world.center_of(row, col)
    heading = _most_open_axis_heading(clearance_m >= robot_radius_m, row, col)
    return Pose(float(x), float(y), heading)


def _most_open_axis_heading(fits: np.ndarray, row: int, col: int) -> float:
    """The axis heading (0, 90, 180 or -90 degrees) along which the robot can drive furthest
    from cell (row, col); ``fits`` marks the cells where the robot's disc fits.

    Only the image's axes: a robot set down by hand stands square to the maze, and its
    first moves then run along the image's walls rather than across them. Ties go to the
    first of +x, +y, -x, -y.
    """
    ahead = (fits[row, col:], fits[row::-1, col], fits[row, col::-1], fits[row:, col])
    runs = [int(np.argmin(ray)) if not ray.all() else ray.size for ray in ahead]
    return _AXIS_HEADINGS[int(np.argmax(runs))]
