"""GET /model (what is loaded, on which provider) and GET /metrics (Prometheus)."""

from __future__ import annotations

import json

from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.deps import ApiKey, State
from service.errors import Busy
from service.schemas import ModelOut

router = APIRouter(tags=["model"], dependencies=[ApiKey])


@router.get("/model", response_model=ModelOut)
async def model(state: State) -> ModelOut:
    """The loaded model, its input spec and the execution provider it really runs on."""
    engine = state.engine
    if engine is None:
        raise Busy(f"not ready: {state.not_ready_reason}", retry_after=5)
    info = engine.info
    props = engine.session.get_modelmeta().custom_metadata_map
    return ModelOut(
        name=info.name,
        version=info.version,
        sha256=engine.sha256,
        provider=engine.provider,
        path=engine.path.name,
        input=json.loads(props["input"]) if "input" in props else {"spec": json.loads(info.spec.to_json())},
        jaw_fraction=info.jaw_fraction,
        training_data=info.training_data,
        checkpoint_sha256=info.checkpoint_sha256,
        base_model=info.base_model,
        providers_skipped=engine.skipped_providers,
        ready=state.ready,
    )


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
async def metrics(state: State) -> Response:
    return Response(generate_latest(state.metrics.registry), media_type=CONTENT_TYPE_LATEST)
