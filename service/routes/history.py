"""GET /stats/latency (recent p50/p99 against the budget) and GET /recent (recent frames, opt-in)."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Response

from service.deps import ApiKey, State
from service.errors import InputError
from service.imageio import encode_depth
from service.overlay import encode
from service.schemas import LatencyStats, RecentOut
from service.state import ServiceState

router = APIRouter(tags=["history"], dependencies=[ApiKey])


@router.get("/stats/latency", response_model=LatencyStats)
async def latency(state: State) -> LatencyStats:
    """End-to-end latency of the last detections (both endpoints), in memory bounded by ``window``."""
    return LatencyStats(**state.latency.stats(state.settings.budget_ms))


@router.get("/recent", response_model=RecentOut, response_model_exclude_none=True)
async def recent(state: State) -> RecentOut:
    """The last ``GRASP_RECENT_FRAMES`` frames answered by /detect, newest first; empty when off."""
    return RecentOut(capacity=state.recent.capacity, frames=state.recent.items())


def _whole(state: ServiceState, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
    frame = state.recent.frame(frame_id)
    if frame is None:
        why = "" if state.recent.keep_frames else " (whole frames are kept only with GRASP_DATASET_DIR set)"
        raise InputError(404, "frame", f"recent frame {frame_id} is not held whole{why}")
    return frame


@router.get("/recent/{frame_id}/rgb.png", response_class=Response, responses={200: {"content": {"image/png": {}}}})
def recent_rgb(state: State, frame_id: int) -> Response:
    """A recent frame's colour as sent, for labelling it (only where the dataset is on).

    A plain ``def``: FastAPI runs it in a worker thread, so encoding a whole frame (~10-20 ms)
    never holds up the event loop's other requests (so does :func:`recent_depth`)."""
    rgb, _ = _whole(state, frame_id)
    return Response(encode(rgb), media_type="image/png")


@router.get("/recent/{frame_id}/depth.tiff", response_class=Response, responses={200: {"content": {"image/tiff": {}}}})
def recent_depth(state: State, frame_id: int) -> Response:
    """A recent frame's depth as float32 metres (NaN = no reading), for labelling it."""
    _, depth = _whole(state, frame_id)
    return Response(encode_depth(depth, "tiff"), media_type="image/tiff")
