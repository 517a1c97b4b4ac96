"""The dataset the robot's operators label: POST/GET/DELETE /dataset/scenes, GET /dataset/archive.

Off (404 saying how to turn it on) unless ``GRASP_DATASET_DIR`` is set; behind the API key like
``/detect``. Frames come in ``/detect``'s formats and are checked the same way (header first,
then size), rectangles strictly (:func:`service.dataset.parse_rectangles`); a scene that fails
any check writes nothing.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, BackgroundTasks, File, Form, Response, UploadFile
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from service.dataset import MAX_LABEL_BYTES, SceneStore, parse_rectangles
from service.deps import BOUNDS, ApiKey, State, read_upload
from service.errors import InputError
from service.imageio import decode_depth, decode_rgb
from service.schemas import ErrorBody
from service.state import ServiceState

router = APIRouter(prefix="/dataset", tags=["dataset"], dependencies=[ApiKey])

ERRORS = {
    400: {"model": ErrorBody, "description": "corrupt or truncated image"},
    401: {"model": ErrorBody, "description": "API key missing or wrong"},
    404: {"model": ErrorBody, "description": "the dataset is off, or no such scene"},
    409: {"model": ErrorBody, "description": "the dataset is full"},
    413: {"model": ErrorBody, "description": "upload, frame or rectangle list over the limits"},
    415: {"model": ErrorBody, "description": "not a supported image type"},
    422: {"model": ErrorBody, "description": "rectangles that are not a frame's rectangles, or sizes that differ"},
}


class SceneOut(BaseModel):
    scene: str = Field(description="its id, pcdNNNN: the folder and file prefix in the dataset")
    positives: int
    negatives: int


class SceneRow(SceneOut):
    width: int
    height: int
    origin: Literal["drawn", "outcomes"] = Field(
        description="drawn: an operator's rectangles; outcomes: the grasps the robot tried (POST /feedback)"
    )


def _store(state: ServiceState) -> SceneStore:
    if state.dataset is None:
        raise InputError(404, "dataset", "the dataset is off: set GRASP_DATASET_DIR to keep labelled scenes")
    return state.dataset


@router.post("/scenes", status_code=201, response_model=SceneOut, responses=ERRORS)
async def add_scene(
    state: State,
    rgb: Annotated[UploadFile, File(description="PNG or JPEG, 8-bit, 3 channels")],
    depth: Annotated[UploadFile, File(description="16-bit PNG (x depth_scale = m) or float32 TIFF (m)")],
    positives: Annotated[
        str, Form(max_length=MAX_LABEL_BYTES, description="Cornell cpos: 4 'x y' lines per rectangle, at least one")
    ] = "",
    negatives: Annotated[str, Form(max_length=MAX_LABEL_BYTES, description="Cornell cneg, the same layout")] = "",
    depth_scale: Annotated[float | None, Form(**BOUNDS["depth_scale"], description="metres per PNG depth unit")] = None,
) -> SceneOut:
    """Keep one labelled frame (201); nothing is written if any part of it is refused."""
    store = _store(state)
    limit = state.settings.max_upload_bytes
    rgb_bytes, depth_bytes = await read_upload(rgb, "rgb", limit), await read_upload(depth, "depth", limit)
    scale = depth_scale if depth_scale is not None else state.settings.default_depth_scale
    colour = await run_in_threadpool(decode_rgb, rgb_bytes, state.limits)
    metres = await run_in_threadpool(decode_depth, depth_bytes, scale, state.limits)
    if colour.shape[:2] != metres.shape:
        (h, w), (dh, dw) = colour.shape[:2], metres.shape
        raise InputError(422, "depth", f"depth is {dw}x{dh} but rgb is {w}x{h}")
    h, w = metres.shape
    most = state.settings.dataset_max_rectangles
    pos = parse_rectangles(positives, "positives", w, h, most)
    neg = parse_rectangles(negatives, "negatives", w, h, most)
    stored = await run_in_threadpool(store.add, colour, metres, pos, neg)
    return SceneOut(scene=stored.scene, positives=stored.positives, negatives=stored.negatives)


@router.get("/scenes", response_model=list[SceneRow], responses=ERRORS)
async def list_scenes(state: State) -> list[SceneRow]:
    rows = await run_in_threadpool(_store(state).scenes)
    return [SceneRow(**vars(r)) for r in rows]


@router.delete("/scenes/{scene}", status_code=204, response_class=Response, responses=ERRORS)
async def delete_scene(state: State, scene: str) -> Response:
    await run_in_threadpool(_store(state).delete, scene)
    return Response(status_code=204)


@router.get(
    "/archive",
    response_class=FileResponse,
    responses={200: {"content": {"application/x-tar": {}}, "description": "every scene, Cornell layout"}, **ERRORS},
)
async def archive(state: State, background: BackgroundTasks) -> FileResponse:
    """A tar of the dataset: ``tar xf`` it and ``grasp finetune --data dataset`` reads it as it is."""
    path = await run_in_threadpool(_store(state).archive)
    background.add_task(path.unlink, missing_ok=True)
    return FileResponse(path, media_type="application/x-tar", filename="dataset.tar", background=background)
