"""POST /detect and /detect/overlay."""

from __future__ import annotations

import time
from typing import Annotated

import cv2
from fastapi import APIRouter, Form, Response
from starlette.concurrency import run_in_threadpool

from models.drawing import PREDICTED, draw_grasps, quality_heatmap
from service.deps import ApiKey, DetectForm, Engine, State
from service.detector import STAGES, Detection, DetectRequest, metric_position, run_detection
from service.schemas import DetectResponse, ErrorBody
from service.state import ServiceState

router = APIRouter(tags=["detection"], dependencies=[ApiKey])

ERRORS = {
    400: {"model": ErrorBody, "description": "corrupt, truncated or empty upload"},
    401: {"model": ErrorBody, "description": "API key missing or wrong"},
    413: {"model": ErrorBody, "description": "upload or frame larger than the limits"},
    415: {"model": ErrorBody, "description": "not a supported image type"},
    422: {"description": "a field is missing or out of range"},
    503: {"model": ErrorBody, "description": "busy or not ready; see Retry-After"},
}


async def _detect(state: ServiceState, engine, req: DetectRequest, endpoint: str) -> tuple[Detection, float]:
    t0 = time.perf_counter()
    async with state.limiter.slot():
        state.metrics.inflight.inc()
        try:
            det = await run_in_threadpool(run_detection, engine, req, state.limits)
        finally:
            state.metrics.inflight.dec()
    total_ms = (time.perf_counter() - t0) * 1e3
    m = state.metrics
    m.latency.labels(endpoint).observe(total_ms / 1e3)
    for stage in STAGES:
        m.stage.labels(stage).observe(det.timing_ms[stage] / 1e3)
    if total_ms > state.settings.budget_ms:
        m.budget_miss.inc()
    return det, total_ms


def _server_timing(det: Detection, total_ms: float) -> str:
    parts = [f"{stage};dur={det.timing_ms[stage]:.2f}" for stage in STAGES]
    return ", ".join([*parts, f"total;dur={total_ms:.2f}"])


@router.post("/detect", response_model=DetectResponse, response_model_exclude_none=True, responses=ERRORS)
async def detect(state: State, engine: Engine, req: DetectForm, response: Response) -> DetectResponse:
    """Grasps for one RGB-D frame, best first, in the pixels of the frame that was sent."""
    det, total_ms = await _detect(state, engine, req, "detect")
    grasps = []
    for g in det.grasps:
        out = g.to_dict()
        if req.intrinsics is not None and (metric := metric_position(g, det.depth, req.intrinsics)) is not None:
            out["position_m"], out["width_m"] = metric
        grasps.append(out)
    response.headers["Server-Timing"] = _server_timing(det, total_ms)
    h, w = det.depth.shape
    return DetectResponse(
        grasps=grasps,
        timing_ms={**det.timing_ms, "total": total_ms},
        budget_ms=state.settings.budget_ms,
        within_budget=total_ms <= state.settings.budget_ms,
        model={
            "name": engine.info.name,
            "version": engine.info.version,
            "sha256": engine.sha256,
            "provider": engine.provider,
        },
        frame={"width": w, "height": h},
    )


@router.post(
    "/detect/overlay",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "the frame with its grasps drawn"}, **ERRORS},
)
async def detect_overlay(
    state: State,
    engine: Engine,
    req: DetectForm,
    heatmap: Annotated[bool, Form(description="blend the quality map under the grasps")] = False,
) -> Response:
    """The same detection, drawn: a PNG a person can check at a glance."""
    det, total_ms = await _detect(state, engine, req, "overlay")
    image = quality_heatmap(det.rgb, det.maps[0], det.prepared.to_frame()) if heatmap else det.rgb
    image = draw_grasps(image, det.grasps, PREDICTED)
    ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding of the overlay failed")
    return Response(png.tobytes(), media_type="image/png", headers={"Server-Timing": _server_timing(det, total_ms)})
