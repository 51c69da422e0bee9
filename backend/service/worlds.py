"""The world catalogue: the bundled mazes in sim_worlds/ (ids = their names) and uploaded ones.

An upload is an image, an optional ROS map_server YAML (its ``image:`` ignored) and form
fields that win over the YAML's (resolution, origin, start, negate, thresholds). It is
decoded by ``backend.sim.world`` (its WorldError messages reach the user), normalised to a
black-on-white PNG and a YAML under a server-made id (the YAML's ``source_rule`` keeps the
rule the user's image was read with), and loaded back from those files, so an uploaded world
behaves exactly like a bundled one.
"""

from __future__ import annotations

import io
import math
import re
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

from PIL import Image, UnidentifiedImageError

from backend.files import write_atomic
from backend.service.disk_space import DiskFullError, is_disk_full
from backend.service.errors import ServiceError
from backend.service.storage import Storage, WorldRecord, new_id
from backend.sim.world import (
    BUNDLED_WORLDS_DIR,
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    DEFAULT_RESOLUTION_M,
    MAX_IMAGE_BYTES,
    MAX_IMAGE_SIDE_PX,
    MAX_YAML_BYTES,
    ImageRule,
    MapYaml,
    World,
    WorldError,
    load_world,
    read_map_yaml,
    world_from_image,
    world_to_png,
    world_to_yaml,
)
from backend.slam.pose import Pose

_V = TypeVar("_V")
_NAME_RE = re.compile(r"[^A-Za-z0-9 ._-]+")


class UploadError(ServiceError):
    """A world upload that cannot be used; ``status`` is the HTTP status that fits."""


@dataclass(frozen=True)
class WorldInfo:
    """What the dashboard needs to list a world and place its image under the map."""

    id: str
    name: str
    source: str  # "bundled" | "uploaded"
    resolution_m: float
    origin: tuple[float, float]
    width_px: int
    height_px: int
    start: Pose
    created: float | None
    # How the walls were read from the world's image (for an upload, the user's image):
    # ROS map_server's fields, see backend.sim.world.ImageRule.
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str


CACHED_WORLDS = 16  # worlds (and their PNGs) kept decoded in memory, least recently used out


def _recall(cache: OrderedDict[str, _V], key: str) -> _V | None:
    value = cache.get(key)
    if value is not None:
        cache.move_to_end(key)
    return value


def _keep(cache: OrderedDict[str, _V], key: str, value: _V) -> None:
    cache[key] = value
    cache.move_to_end(key)
    while len(cache) > CACHED_WORLDS:
        cache.popitem(last=False)


class WorldCatalogue:
    """Bundled and uploaded worlds by id; loaded worlds are cached (they are immutable)."""

    def __init__(self, storage: Storage, bundled_dir: Path = BUNDLED_WORLDS_DIR) -> None:
        self._storage = storage
        self._bundled = {p.stem: p for p in sorted(bundled_dir.glob("*.yaml"))}
        # Least recently used first; a 4096 x 4096 world is 16 MB, so the cache is bounded.
        self._cache: OrderedDict[str, World] = OrderedDict()
        self._png: OrderedDict[str, bytes] = OrderedDict()
        self._lock = threading.Lock()

    def ids(self) -> list[str]:
        return [*self._bundled, *(r.id for r in self._storage.list_worlds())]

    def list(self) -> list[WorldInfo]:
        return [self.info(world_id) for world_id in self.ids()]

    def exists(self, world_id: str) -> bool:
        return world_id in self._bundled or self._storage.get_world(world_id) is not None

    def info(self, world_id: str) -> WorldInfo:
        """KeyError for an unknown id."""
        world = self.load(world_id)
        record = self._storage.get_world(world_id) if world_id not in self._bundled else None
        return WorldInfo(
            id=world_id,
            name=record.name if record else world.name,
            source=record.source if record else "bundled",
            resolution_m=world.resolution_m,
            origin=world.origin,
            width_px=world.cols,
            height_px=world.rows,
            start=world.start,
            created=record.created if record else None,
            negate=world.rule.negate,
            occupied_thresh=world.rule.occupied_thresh,
            free_thresh=world.rule.free_thresh,
            mode=world.rule.mode,
        )

    def load(self, world_id: str) -> World:
        """The World for an id; KeyError if there is none."""
        with self._lock:
            cached = _recall(self._cache, world_id)
        if cached is not None:
            return cached
        if world_id in self._bundled:
            world = load_world(self._bundled[world_id])
        elif self._storage.get_world(world_id) is not None:
            world = load_world(self._storage.world_yaml_path(world_id))
        else:
            raise KeyError(world_id)
        with self._lock:
            _keep(self._cache, world_id, world)
        return world

    def image_png(self, world_id: str) -> bytes:
        """The world's walls as PNG (black = wall), whatever format it was given in."""
        with self._lock:
            cached = _recall(self._png, world_id)
        if cached is not None:
            return cached
        if world_id in self._bundled:
            data = world_to_png(self.load(world_id))
        elif self._storage.get_world(world_id) is not None:
            data = self._storage.world_image_path(world_id).read_bytes()
        else:
            raise KeyError(world_id)
        with self._lock:
            _keep(self._png, world_id, data)
        return data

    def is_bundled(self, world_id: str) -> bool:
        return world_id in self._bundled

    def delete(self, world_id: str) -> None:
        """Forget an uploaded world and remove its files (sessions made on it keep theirs)."""
        with self._lock:
            self._cache.pop(world_id, None)
            self._png.pop(world_id, None)
        self._storage.delete_world(world_id)

    def upload(
        self,
        image: bytes,
        *,
        yaml_text: bytes | None = None,
        name: str | None = None,
        resolution_m: float | None = None,
        origin: tuple[float | None, float | None] = (None, None),
        start: tuple[float | None, float | None, float | None] = (None, None, None),
        negate: bool | None = None,
        occupied_thresh: float | None = None,
        free_thresh: float | None = None,
    ) -> str:
        """Check, normalise and store an uploaded world; returns its id. Raises UploadError.

        ``yaml_text`` is a ROS map_server YAML (its ``image`` is ignored: ``image`` is the
        picture); every other argument that is not None overrides the YAML's field, and
        without either map_server's defaults hold (0.01 m per pixel, origin (0, 0), negate
        0, occupied_thresh 0.65, free_thresh 0.196, the roomiest start)."""
        if len(image) > MAX_IMAGE_BYTES:
            raise UploadError(
                413,
                f"the image is {len(image) / (1024 * 1024):.1f} MB; the limit is "
                f"{MAX_IMAGE_BYTES // (1024 * 1024)} MB — save it as a black-and-white PNG "
                "or scale it down",
            )
        self._storage.check_room("world", len(image))  # 507 before the work of decoding
        display_name = _display_name(name)
        spec = _read_yaml_upload(yaml_text) if yaml_text is not None else None
        _check_threshold_fields(occupied_thresh, free_thresh)
        rule = spec.rule if spec is not None else ImageRule()
        rule = replace(
            rule,
            negate=rule.negate if negate is None else bool(negate),
            occupied_thresh=rule.occupied_thresh if occupied_thresh is None else occupied_thresh,
            free_thresh=rule.free_thresh if free_thresh is None else free_thresh,
        )
        try:
            world = world_from_image(
                image,
                name=display_name,
                resolution_m=_resolution(resolution_m, spec),
                origin=_origin(origin, spec),
                start=_start_pose(start, spec),
                negate=rule.negate,
                occupied_thresh=rule.occupied_thresh,
                free_thresh=rule.free_thresh,
                mode=rule.mode,
            )
        except WorldError as error:
            status = _status_for(image)
            raise UploadError(status, _upload_message(str(error), image, status)) from error
        world_id = new_id()
        image_path = self._storage.world_image_path(world_id)
        yaml_path = self._storage.world_yaml_path(world_id)
        try:
            write_atomic(image_path, world_to_png(world))
            write_atomic(yaml_path, world_to_yaml(world, f"{world_id}.png").encode())
            del world  # its walls go before the stored copy is read
            stored = load_world(yaml_path)  # what every later load will see
            self._storage.add_world(
                WorldRecord(
                    id=world_id,
                    name=display_name,
                    source="uploaded",
                    resolution_m=stored.resolution_m,
                    start=(stored.start.x, stored.start.y, stored.start.theta),
                    created=time.time(),
                )
            )
        except (OSError, DiskFullError) as error:
            image_path.unlink(missing_ok=True)
            yaml_path.unlink(missing_ok=True)
            if isinstance(error, DiskFullError) or is_disk_full(error):
                raise DiskFullError("the world could not be stored") from None
            raise
        with self._lock:
            _keep(self._cache, world_id, stored)
        return world_id


def _display_name(name: str | None) -> str:
    """A name for lists only (never a path): printable, short, with a default."""
    cleaned = _NAME_RE.sub("", Path(name or "").stem if name else "").strip()[:64]
    return cleaned or "uploaded world"


def _check_threshold_fields(occupied_thresh: float | None, free_thresh: float | None) -> None:
    defaults = {"occupied_thresh": DEFAULT_OCCUPIED_THRESH, "free_thresh": DEFAULT_FREE_THRESH}
    for label, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise UploadError(
                422,
                f"{label} must be a probability between 0 and 1 (map_server's default: "
                f"{defaults[label]:g}), got {value!r}",
            )


def _start_pose(
    start: tuple[float | None, float | None, float | None], spec: MapYaml | None = None
) -> Pose | None:
    """The form's start pose, else the YAML's, else None (the roomiest spot)."""
    x, y, theta = start
    if x is None and y is None:
        if theta is not None:
            raise UploadError(422, "start_theta needs start_x and start_y as well")
        return spec.start if spec is not None else None
    if x is None or y is None:
        raise UploadError(422, "give both start_x and start_y (metres, world coordinates)")
    return Pose(x, y, 0.0 if theta is None else theta)


def _read_yaml_upload(yaml_text: bytes) -> MapYaml:
    """An uploaded map_server YAML's fields (422 naming the one that is wrong)."""
    if len(yaml_text) > MAX_YAML_BYTES:
        raise UploadError(
            413, f"the YAML is {len(yaml_text)} bytes; a world YAML is a few lines (limit 64 KB)"
        )
    try:
        text = yaml_text.decode("utf-8")
    except UnicodeDecodeError as error:
        raise UploadError(
            422, f"the YAML file is not UTF-8 text ({error}) — is it the map's .yaml?"
        ) from error
    try:
        return read_map_yaml(text)
    except WorldError as error:
        raise UploadError(422, f"the YAML file: {error}") from error


def _resolution(resolution_m: float | None, spec: MapYaml | None) -> float:
    if resolution_m is not None:
        return resolution_m
    if spec is None:
        return DEFAULT_RESOLUTION_M
    if spec.resolution_m is None:
        raise UploadError(
            422,
            "the YAML file: YAML field resolution is missing — add it (metres per pixel, "
            "e.g. 0.01) or send the form field resolution",
        )
    return spec.resolution_m


def _origin(origin: tuple[float | None, float | None], spec: MapYaml | None) -> tuple[float, float]:
    x, y = origin
    if spec is not None and spec.origin is None and (x is None or y is None):
        raise UploadError(
            422,
            "the YAML file: YAML field origin is missing — add it ([x, y, yaw] of the "
            "lower-left pixel, e.g. [0, 0, 0]) or send the form fields origin_x and origin_y",
        )
    yaml_x, yaml_y = spec.origin if spec is not None and spec.origin is not None else (0.0, 0.0)
    return (yaml_x if x is None else x, yaml_y if y is None else y)


def _upload_message(message: str, image: bytes, status: int) -> str:
    """The world's error, or for a YAML sent as the image, where it should go."""
    if status == 415 and _looks_like_map_yaml(image):
        return (
            "the image is a map_server YAML, not an image — send it as the yaml file and the "
            "picture it names (its image: field) as the image"
        )
    return message


def _looks_like_map_yaml(data: bytes) -> bool:
    try:
        text = data[:MAX_YAML_BYTES].decode("utf-8")
    except UnicodeDecodeError:
        return False
    return bool(re.search(r"^\s*(resolution|origin|image)\s*:", text, re.MULTILINE))


def _status_for(image: bytes) -> int:
    """413 for too large, 415 for not an image, 422 for an image that is no usable world."""
    try:
        with Image.open(io.BytesIO(image)) as probe:
            width, height = probe.size
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError):
        return 415
    if width > MAX_IMAGE_SIDE_PX or height > MAX_IMAGE_SIDE_PX:
        return 413
    return 422
