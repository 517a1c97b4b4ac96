"""GET /healthz (the process answers) and /readyz (model loaded and warmed). Never behind the API key."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from service.deps import State

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz() -> dict[str, str]:
    return {"status": "alive"}


@router.get("/readyz", responses={503: {"description": "model not loaded or not warmed yet"}})
async def readyz(state: State) -> JSONResponse:
    if state.ready:
        return JSONResponse({"status": "ready"})
    return JSONResponse({"status": "not ready", "detail": state.not_ready_reason}, 503, headers={"Retry-After": "5"})
