"""REST routes for worlds: list, upload (image + optional YAML and fields), details, image."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, UploadFile
from fastapi.responses import Response
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from backend.service.dependencies import Sessions, Settings, Worlds
from backend.service.errors import ServiceError
from backend.service.worlds import WorldCatalogue, WorldInfo

router = APIRouter(prefix="/api/worlds", tags=["worlds"])


class WorldOut(BaseModel):
    """A world as the dashboard lists it; ``image_url`` draws it, ``origin`` places it (metres)."""

    id: str
    name: str
    source: str
    resolution_m: float
    origin: tuple[float, float]
    width_px: int
    height_px: int
    start: tuple[float, float, float]
    image_url: str
    created: float | None
    negate: bool  # how the walls were read from the image (uploads: the uploaded one)
    occupied_thresh: float
    free_thresh: float
    mode: str

    @classmethod
    def of(cls, info: WorldInfo) -> WorldOut:
        return cls(**vars(info), image_url=f"/api/worlds/{info.id}/image")


class CreatedOut(BaseModel):
    id: str


def _unknown_world(world_id: str) -> ServiceError:
    return ServiceError(404, f"no world with id {world_id!r}; GET /api/worlds lists them")


def _info(worlds: WorldCatalogue, world_id: str) -> WorldInfo:
    try:
        return worlds.info(world_id)
    except KeyError:
        raise _unknown_world(world_id) from None


@router.get("", response_model=list[WorldOut])
def list_worlds(worlds: Worlds) -> list[WorldOut]:
    """Bundled worlds first (their ids are their names), then uploaded ones, oldest first."""
    return [WorldOut.of(info) for info in worlds.list()]


async def _read_limited(upload: UploadFile, limit: int, what: str) -> bytes:
    """Read at most ``limit`` bytes; a larger upload is refused before it is all in memory."""
    data = await upload.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(
            413,
            f"the {what} is larger than {limit / (1024 * 1024):.3g} MB, the limit — "
            "scale it down or save it as a black-and-white PNG",
        )
    return data


@router.post("", status_code=201, response_model=CreatedOut)
async def upload_world(
    worlds: Worlds,
    settings: Settings,
    image: Annotated[
        UploadFile, File(description="PNG, PGM or JPG; dark pixels are walls (light with negate)")
    ],
    yaml: Annotated[
        UploadFile | None,
        File(description="ROS map_server YAML (optional; its image: is ignored, `image` is used)"),
    ] = None,
    name: Annotated[str | None, Form(description="display name (default: the file's)")] = None,
    resolution: Annotated[
        float | None, Form(description="metres per pixel (the YAML's, else 0.01)")
    ] = None,
    origin_x: Annotated[
        float | None, Form(description="x of the lower-left corner, metres (the YAML's, else 0)")
    ] = None,
    origin_y: Annotated[
        float | None, Form(description="y of the lower-left corner, metres (the YAML's, else 0)")
    ] = None,
    start_x: Annotated[float | None, Form(description="start x, metres, world frame")] = None,
    start_y: Annotated[float | None, Form(description="start y, metres, world frame")] = None,
    start_theta: Annotated[float | None, Form(description="start heading, radians")] = None,
    negate: Annotated[
        bool | None, Form(description="1/true: light pixels are walls (the YAML's, else 0)")
    ] = None,
    occupied_thresh: Annotated[
        float | None, Form(description="occupied where occupancy > this (the YAML's, else 0.65)")
    ] = None,
    free_thresh: Annotated[
        float | None,
        Form(description="floor where occupancy < this, else wall (the YAML's, else 0.196)"),
    ] = None,
) -> CreatedOut:
    """Upload a maze image, with a map_server YAML or form fields or both (the fields win).

    Occupancy p = (255 - v) / 255 (v / 255 with negate); the floor is where p < free_thresh,
    every other pixel is wall. Without a start the robot starts where it has most room."""
    image_bytes = await _read_limited(image, settings.max_image_bytes, "image")
    yaml_bytes = None
    if yaml is not None:
        yaml_bytes = await _read_limited(yaml, settings.max_yaml_bytes, "YAML file")
    world_id = await run_in_threadpool(  # decoding a 4096² image takes a while
        worlds.upload,
        image_bytes,
        yaml_text=yaml_bytes,
        name=name or image.filename,
        resolution_m=resolution,
        origin=(origin_x, origin_y),
        start=(start_x, start_y, start_theta),
        negate=negate,
        occupied_thresh=occupied_thresh,
        free_thresh=free_thresh,
    )
    return CreatedOut(id=world_id)


@router.delete("/{world_id}", status_code=204, responses={404: {}, 409: {}})
def delete_world(sessions: Sessions, world_id: str) -> None:
    """Delete an uploaded world (bundled ones stay, and so does one a session runs on)."""
    sessions.delete_world(world_id)


@router.get("/{world_id}", response_model=WorldOut)
def get_world(worlds: Worlds, world_id: str) -> WorldOut:
    return WorldOut.of(_info(worlds, world_id))


@router.get("/{world_id}/image", response_class=Response)
def get_world_image(worlds: Worlds, world_id: str) -> Response:
    """The walls as PNG (black = wall, row 0 at the top); place it with the world's ``origin``."""
    try:
        data = worlds.image_png(world_id)
    except KeyError:
        raise _unknown_world(world_id) from None
    return Response(data, media_type="image/png", headers={"Cache-Control": "max-age=3600"})
