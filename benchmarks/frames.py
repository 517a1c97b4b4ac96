"""The frames the latency benchmarks send: real Cornell frames, composites of real objects, or a generated
one, and how each is encoded the way a camera sends it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.datasets import load_cornell
from service.imageio import depth_millimetres, encode_depth, encode_rgb
from service.warmup import generated_frame

__all__ = ["EncodedFrame", "composite_frames", "encode", "load_frames", "raw_depth"]

Frame = tuple[np.ndarray, np.ndarray]  # RGB uint8, depth float32 metres (NaN = hole)


@dataclass(frozen=True)
class EncodedFrame:
    rgb: bytes
    depth: bytes
    rgb_format: str = "png"
    depth_format: str = "png"

    def files(self, rgb: bytes | None = None) -> dict[str, tuple[str, bytes, str]]:
        """The multipart fields of one /detect request (``rgb`` replaces the colour file's bytes)."""
        return {
            "rgb": (f"rgb.{self.rgb_format}", self.rgb if rgb is None else rgb, f"image/{self.rgb_format}"),
            "depth": (f"depth.{self.depth_format}", self.depth, f"image/{self.depth_format}"),
        }


def load_frames(data: Path | None, count: int) -> list[Frame]:
    if data is None:
        return [generated_frame()]
    scenes = load_cornell(data, limit=count)[0]
    return [(s.rgb, s.depth) for s in scenes]


def composite_frames(data: Path, objects: int, count: int, seed: int = 0) -> list[Frame]:
    """``count`` frames of ``objects`` real objects apart on a table (the clutter benchmark's composites)."""
    from benchmarks.clutter import compose_frames, load_pool

    return [(c.rgb, c.depth) for c in compose_frames(load_pool(data), objects, count, seed)]


def encode(rgb: np.ndarray, depth: np.ndarray, rgb_format: str = "png", depth_format: str = "png") -> EncodedFrame:
    """Colour as PNG or JPEG (:func:`service.imageio.encode_rgb`); depth as a 16-bit millimetre PNG (what a
    RealSense writes) or an uncompressed float32 TIFF in metres (:func:`service.imageio.encode_depth`)."""
    return EncodedFrame(
        encode_rgb(rgb, rgb_format),
        encode_depth(raw_depth(depth, depth_format), depth_format),
        rgb_format,
        depth_format,
    )


def raw_depth(depth: np.ndarray, depth_format: str) -> np.ndarray:
    """What the robot holds: uint16 millimetres (the PNG's pixels) or float32 metres (the TIFF's), 0 = hole."""
    if depth_format == "tiff":
        return np.nan_to_num(depth, nan=0.0).astype(np.float32)
    return depth_millimetres(depth)
