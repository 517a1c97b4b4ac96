"""Start-up warms the whole frame path: a generated frame through run_detection each way a request comes."""

from __future__ import annotations

import time

import httpx
import pytest

from models.views import view_named
from service.engine import OnnxEngine
from service.errors import InputError
from service.imageio import FrameLimits
from service.warmup import generated_frame, warm_pipeline
from tests.service.conftest import run_server

LIMITS = FrameLimits(max_pixels=4096 * 4096, max_side=4096, min_side=16)


def test_the_generated_frame_shows_a_box_standing_on_a_tilted_table() -> None:
    rgb, depth = generated_frame(320, 240)
    assert rgb.shape == (240, 320, 3) and depth.shape == (240, 320)
    box = rgb[..., 0] < 100
    assert 0.005 < box.mean() < 0.1
    assert depth[~box].min() >= 0.8 and depth[box].max() < depth[~box].max()  # the box stands up


def test_warm_pipeline_runs_each_request_form_and_refuses_what_a_request_would(served_model) -> None:
    engine = OnnxEngine.from_path(served_model, providers=["cpu"])
    warm_pipeline(engine, LIMITS, view_named("clutter", any_size=engine.any_size), (640, 480))
    with pytest.raises(InputError, match="smaller than the 16-pixel minimum"):
        warm_pipeline(engine, LIMITS, None, (8, 8))


def test_a_warmup_frame_the_limits_refuse_keeps_the_service_not_ready(served_model, tmp_path) -> None:
    with run_server(served_model, tmp_path, wait_ready=False, GRASP_WARMUP_FRAME="8x8") as server:
        deadline, body = time.monotonic() + 60, {}
        while time.monotonic() < deadline:
            try:
                r = httpx.get(server.url + "/readyz", timeout=2)
            except httpx.TransportError:
                time.sleep(0.2)
                continue
            body = r.json()
            if "failed" in body.get("detail", ""):
                break
            time.sleep(0.2)
        assert r.status_code == 503 and body["detail"] == "warm-up failed: InputError"
        assert httpx.get(server.url + "/healthz", timeout=2).status_code == 200
