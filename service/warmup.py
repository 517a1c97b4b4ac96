"""Warm the whole frame path before ``/readyz`` says ready, not only the network.

Running the network on zeros allocates its buffers, but the first real frame still paid for every
other first call: the PNG and TIFF decoders, the depth path's worker thread, the support fit, the
inpainting, the colour glance. ``python -m benchmarks.first_frame`` (three restarts, Cornell
``pcd0125``, the 2026-12-17 machine): without this the first ``/detect`` after ready took 181 ms
(decode 44, preprocess 60) against 95 ms for the later ones; with it 105 against 94 ms
(``benchmarks/results/first_frame{_before,}.json``). So start-up sends a generated frame through the
same path as a request, as files (16-bit PNG and float TIFF depth) and as raw arrays.
"""

from __future__ import annotations

import cv2
import numpy as np

from models.views import View
from service.detector import DetectRequest, run_detection
from service.engine import OnnxEngine
from service.imageio import FrameLimits
from service.state import ServiceState

__all__ = ["generated_frame", "warm", "warm_pipeline"]


def generated_frame(width: int = 640, height: int = 480) -> tuple[np.ndarray, np.ndarray]:
    """A tabletop: a tilted plane 0.8-1.3 m away with a 4 cm tall dark box on it (RGB uint8, metres)."""
    rows = np.arange(height, dtype=np.float32)[:, None]
    depth = np.repeat(0.8 + 0.5 * rows / height, width, axis=1)
    rgb = np.full((height, width, 3), 235, np.uint8)
    box = cv2.boxPoints(((width * 0.45, height * 0.55), (width * 0.2, height * 0.08), 30.0)).astype(np.int32)
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, [box], 1)
    depth[mask > 0] -= 0.04
    rgb[mask > 0] = (40, 40, 60)
    return rgb, depth


def _request(rgb: bytes | np.ndarray, depth: bytes | np.ndarray, depth_scale: float = 0.001) -> DetectRequest:
    return DetectRequest(rgb, depth, depth_scale, roi=None, top_k=1, min_quality=0.0, intrinsics=None)


def warm_pipeline(engine: OnnxEngine, limits: FrameLimits, view: View, frame_size: tuple[int, int]) -> None:
    """One generated ``frame_size`` (width, height) frame through :func:`run_detection` each way a request comes."""
    rgb, depth = generated_frame(*frame_size)
    rgb_png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()
    depth_png = cv2.imencode(".png", np.round(depth * 1000).astype(np.uint16))[1].tobytes()
    depth_tiff = cv2.imencode(".tiff", depth)[1].tobytes()
    for req in (_request(rgb_png, depth_png), _request(rgb_png, depth_tiff), _request(rgb, depth)):
        run_detection(engine, req, limits, view)


def warm(engine: OnnxEngine, state: ServiceState) -> None:
    """Everything a first frame would pay for: every input shape of the network, then the frame path.

    One function for the start-up and for a hot swap, so a swapped-in model is as warm as the first.
    """
    s = state.settings
    engine.warmup(s.warmup_runs, state.warmup_shapes(engine))
    warm_pipeline(engine, state.limits, state.view(engine), s.warmup_frame)
