"""Warm the whole frame path before ``/readyz`` says ready, not only the network.

Running the network on zeros allocates its buffers, but the first real frame still paid for every
other first call: the PNG and TIFF decoders, the depth path's worker thread, the support fit, the
inpainting, the colour glance (measured by ``benchmarks/first_frame.py``, in
``benchmarks/results/first_frame{_before,}.json``).
So start-up, and every hot swap, sends a generated frame through the same path as a request, as
files (16-bit PNG and float TIFF depth) and as raw arrays, after every input shape the served view
may give the network has run once.
"""

from __future__ import annotations

import cv2
import numpy as np

from models.views import TableView, View, table_plan, view_named
from service.detector import DetectRequest, run_detection
from service.engine import OnnxEngine
from service.imageio import FrameLimits, encode_depth, encode_rgb
from service.settings import Settings

__all__ = ["generated_frame", "served_view", "warm", "warm_pipeline", "warmup_shapes"]


def served_view(settings: Settings, any_size: bool) -> View:
    """``GRASP_VIEW`` as a view of :mod:`models.views` for a model file that takes any input size or not.

    A file that takes only 224 x 224 inputs cannot be shown the whole table: clutter then falls back
    to the object view; ``table`` needs a file of any size (refused here, so at start and on a swap).
    """
    return view_named(settings.view, settings.view_zoom, any_size)


def warmup_shapes(settings: Settings, engine: OnnxEngine) -> list[tuple[int, int]]:
    """The input shapes this service will run: the square views and, where the view may show the
    whole table, the table view of a ``GRASP_WARMUP_FRAME`` frame."""
    size = engine.info.spec.size
    view = served_view(settings, engine.any_size)
    table = view if isinstance(view, TableView) else getattr(view, "table", None)
    if table is None:
        return [(size, size)]
    width, height = settings.warmup_frame
    return [(size, size), table_plan((height, width), size, table).shape]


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
    rgb_png = encode_rgb(rgb)
    for req in (
        _request(rgb_png, encode_depth(depth, "png")),
        _request(rgb_png, encode_depth(depth)),
        _request(rgb, depth),
    ):
        run_detection(engine, req, limits, view)


def warm(engine: OnnxEngine, settings: Settings) -> None:
    """Everything a first frame would pay for: every input shape of the network, then the frame path.

    One function for the start-up and for a hot swap, so a swapped-in model is as warm as the first.
    """
    engine.warmup(settings.warmup_runs, warmup_shapes(settings, engine))
    warm_pipeline(engine, settings.frame_limits(), served_view(settings, engine.any_size), settings.warmup_frame)
