"""The world catalogue: the bundled mazes in sim_worlds/ (ids = their names) and uploaded ones.

Uploads are decoded by ``backend.sim.world`` (its WorldError messages reach the
user), normalised to a black-on-white PNG and a YAML under a server-made id, and
loaded back from those files, so an uploaded world behaves exactly like a bundled one.
"""

from __future__ import annotations

import io
import re
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import yaml
from PIL import Image, UnidentifiedImageError

from backend.files import write_atomic
from backend.service.disk_space import DiskFullError, is_disk_full
from backend.service.errors import ServiceError
from backend.service.storage import Storage, WorldRecord, new_id
from backend.sim.world import (
    BUNDLED_WORLDS_DIR,
    DEFAULT_RESOLUTION_M,
    MAX_IMAGE_BYTES,
    MAX_IMAGE_SIDE_PX,
    MAX_YAML_BYTES,
    World,
    WorldError,
    load_world,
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
        start: tuple[float | None, float | None, float | None] = (None, None, None),
    ) -> str:
        """Check, normalise and store an uploaded world; returns its id. Raises UploadError."""
        if len(image) > MAX_IMAGE_BYTES:
            raise UploadError(
                413,
                f"the image is {len(image) / (1024 * 1024):.1f} MB; the limit is "
                f"{MAX_IMAGE_BYTES // (1024 * 1024)} MB — save it as a black-and-white PNG "
                "or scale it down",
            )
        self._storage.check_room("world", len(image))  # 507 before the work of decoding
        display_name = _display_name(name)
        try:
            if yaml_text is not None:
                if any(v is not None for v in (resolution_m, *start)):
                    raise UploadError(
                        422,
                        "send either a yaml file or the fields resolution/start_x/start_y/"
                        "start_theta, not both",
                    )
                world = _world_from_yaml_upload(image, yaml_text)
            else:
                world = world_from_image(
                    image,
                    name=display_name,
                    resolution_m=DEFAULT_RESOLUTION_M if resolution_m is None else resolution_m,
                    start=_start_pose(start),
                )
        except WorldError as error:
            raise UploadError(_status_for(image), str(error)) from error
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


def _start_pose(start: tuple[float | None, float | None, float | None]) -> Pose | None:
    x, y, theta = start
    if x is None and y is None:
        if theta is not None:
            raise UploadError(422, "start_theta needs start_x and start_y as well")
        return None
    if x is None or y is None:
        raise UploadError(422, "give both start_x and start_y (metres, world coordinates)")
    return Pose(x, y, 0.0 if theta is None else theta)


def _world_from_yaml_upload(image: bytes, yaml_text: bytes) -> World:
    """Read an uploaded map_server YAML with the uploaded image, whatever file name it names."""
    if len(yaml_text) > MAX_YAML_BYTES:
        raise UploadError(
            413, f"the YAML is {len(yaml_text)} bytes; a world YAML is a few lines (limit 64 KB)"
        )
    try:
        doc = yaml.safe_load(yaml_text.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as error:
        raise UploadError(422, f"the YAML file is not valid YAML ({error})") from error
    if not isinstance(doc, dict):
        raise UploadError(
            422,
            "a world YAML must be a mapping with the fields resolution, origin (and optionally "
            "negate, occupied_thresh, free_thresh, start)",
        )
    doc["image"] = "image"  # the uploaded image, under our name; the user's name is ignored
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "image").write_bytes(image)
        yaml_path = Path(folder) / "world.yaml"
        yaml_path.write_text(yaml.safe_dump(doc), encoding="utf-8")
        try:
            return load_world(yaml_path)
        except WorldError as error:
            message = str(error).replace(f"{yaml_path}: ", "").replace(str(folder), "")
            raise WorldError(message.replace("image: ", "", 1)) from error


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
