"""The network input of a view of an RGB-D frame: its colour planes and its depth channel.

One set of functions makes every input a model sees: training warps a frame with an augmenting
matrix (:func:`prepare`), evaluation and serving with the matrix of the view :mod:`models.views`
chooses (:func:`models.pipeline.view_input`, which shares one warp of the depth with the objects'
heights). Both stack :func:`rgb_channels` and :func:`depth_channel_of` the same way.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from models.support import MAX_SUPPORT_DEGREE, support_surface

__all__ = [
    "MISSING_DEPTH",
    "InputSpec",
    "Prepared",
    "RandomAffine",
    "depth_channel",
    "depth_channel_of",
    "missing_depth_channel",
    "prepare",
    "rgb_channels",
    "stack_input",
    "warp_depth",
]

CHANNEL_SETS = {4: ("r", "g", "b", "depth"), 3: ("r", "g", "b"), 1: ("depth",)}

# The depth channel of a training sample that has no depth (an RGB-only crop, or an RGB-D sample
# whose depth is dropped): the channel's floor, "a full depth range below the support", over the
# whole view. 0 would claim a flat, empty table, and the network would learn that objects it can
# see in colour stand on nothing; -1 everywhere is no height profile a real frame makes under an
# object, so the network can learn it as "depth unknown: read the colour". Served frames always
# carry depth; this value never reaches the service.
MISSING_DEPTH = -1.0


@dataclass(frozen=True)
class InputSpec:
    """What the network expects; written into the ONNX metadata so serving never hard-codes it."""

    size: int = 224
    in_channels: int = 4
    depth_range_m: float = 0.15
    width_scale: float = 100.0
    # Total degree of the polynomial support surface that depth is measured against (models
    # before 1.3 carry no such field and were trained on 2; see support_surface).
    support_degree: int = 2

    def __post_init__(self) -> None:
        if self.in_channels not in CHANNEL_SETS:
            raise ValueError(f"in_channels must be one of {sorted(CHANNEL_SETS)}, got {self.in_channels}")
        if self.size < 32 or self.depth_range_m <= 0 or self.width_scale <= 0:
            raise ValueError(f"invalid input spec {self}")
        if not 1 <= self.support_degree <= MAX_SUPPORT_DEGREE:
            raise ValueError(f"support_degree must be in 1..{MAX_SUPPORT_DEGREE}, got {self.support_degree}")

    @property
    def channels(self) -> tuple[str, ...]:
        return CHANNEL_SETS[self.in_channels]

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> InputSpec:
        return cls(**json.loads(text))


@dataclass(frozen=True)
class Prepared:
    """A network input and the frame -> input similarity that produced it."""

    tensor: np.ndarray  # (C, size, size) float32
    to_input: np.ndarray  # (2, 3) float64

    @property
    def scale(self) -> float:
        """Input pixels per frame pixel."""
        return float(math.hypot(self.to_input[0, 0], self.to_input[1, 0]))

    def to_frame(self) -> np.ndarray:
        return cv2.invertAffineTransform(self.to_input)


def depth_channel_of(depth: np.ndarray, surface: np.ndarray | None, spec: InputSpec) -> np.ndarray:
    """The view's depth (metres, NaN = hole) as the network reads it: height above ``surface`` (the
    degree-``spec.support_degree`` support fit of this very depth) in units of ``depth_range_m``,
    clipped to [-1, 1], holes inpainted; all 0 where no surface could be fitted."""
    holes = ~np.isfinite(depth)
    if surface is None:
        return np.zeros_like(depth, dtype=np.float32)
    out = np.clip((surface - depth) / spec.depth_range_m, -1.0, 1.0).astype(np.float32)
    if holes.any():
        out[holes] = 0.0
        out = cv2.inpaint(out, holes.astype(np.uint8), 3, cv2.INPAINT_NS)
    return out


def _input_size(spec: InputSpec, shape: tuple[int, int] | None) -> tuple[int, int]:
    """OpenCV's (width, height) of an input of ``shape`` (H, W); the square network input by default."""
    h, w = shape if shape is not None else (spec.size, spec.size)
    return w, h


def rgb_channels(
    rgb: np.ndarray, spec: InputSpec, to_input: np.ndarray, shape: tuple[int, int] | None = None
) -> list[np.ndarray]:
    """The colour planes of the view, in [0, 1] less their frame mean (indifferent to exposure).

    ``shape`` (H, W): the input's size where it is not the square the network was trained on (a
    fully convolutional network takes any multiple of its stride).
    """
    view = cv2.warpAffine(
        rgb, to_input, _input_size(spec, shape), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    # cv2.mean is ~100x faster than numpy's strided per-channel mean on an (n*n, 3) array.
    mean = np.asarray(cv2.mean(view)[:3], dtype=np.float32)
    return list(cv2.split((view.astype(np.float32) - mean) * np.float32(1 / 255)))


def warp_depth(
    depth: np.ndarray, spec: InputSpec, to_input: np.ndarray, shape: tuple[int, int] | None = None
) -> np.ndarray:
    """The view's depth in metres; NaN holes stay NaN through the bilinear warp (inpainted later, not averaged in)."""
    return cv2.warpAffine(
        depth.astype(np.float32, copy=False),
        to_input,
        _input_size(spec, shape),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )


def depth_channel(
    depth: np.ndarray, spec: InputSpec, to_input: np.ndarray, shape: tuple[int, int] | None = None
) -> np.ndarray:
    """The view's height above the support surface; ``depth`` in metres, NaN = hole."""
    warped = warp_depth(depth, spec, to_input, shape)
    return depth_channel_of(warped, support_surface(warped, spec.support_degree), spec)


def missing_depth_channel(spec: InputSpec) -> np.ndarray:
    return np.full((spec.size, spec.size), MISSING_DEPTH, np.float32)


def prepare(
    rgb: np.ndarray, depth: np.ndarray, spec: InputSpec, to_input: np.ndarray, shape: tuple[int, int] | None = None
) -> Prepared:
    """Warp ``rgb`` (uint8 RGB) and ``depth`` (metres, NaN = hole) into a normalised network input."""
    channels = rgb_channels(rgb, spec, to_input, shape) if "r" in spec.channels else []
    if "depth" in spec.channels:
        channels.append(depth_channel(depth, spec, to_input, shape))
    return stack_input(channels, to_input)


def stack_input(channels: list[np.ndarray], to_input: np.ndarray) -> Prepared:
    return Prepared(np.ascontiguousarray(np.stack(channels), dtype=np.float32), np.asarray(to_input, np.float64))


@dataclass(frozen=True)
class RandomAffine:
    """Joint augmentation of image and rectangles: rotation, zoom, translation and mirror.

    It returns a matrix composed after the view matrix, so augmented inputs are made by the same
    :func:`prepare` as served ones and rectangles move with :func:`models.geometry.transform_grasps`.
    """

    max_rotation: float = math.pi
    zoom: tuple[float, float] = (0.8, 1.4)
    max_shift: float = 0.15
    flip: bool = True

    def __call__(self, base: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
        angle = rng.uniform(-self.max_rotation, self.max_rotation)
        zoom = math.exp(rng.uniform(math.log(self.zoom[0]), math.log(self.zoom[1])))
        shift = rng.uniform(-self.max_shift, self.max_shift, size=2) * size
        c = size / 2
        aug = cv2.getRotationMatrix2D((c, c), math.degrees(angle), zoom)
        aug[:, 2] += shift
        if self.flip and rng.random() < 0.5:
            aug = np.array([[-1, 0, size - 1], [0, 1, 0]], dtype=np.float64) @ np.vstack([aug, [0, 0, 1]])
        return aug @ np.vstack([base, [0, 0, 1]])
