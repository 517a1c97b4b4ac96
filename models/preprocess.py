"""The one preprocessing path from an RGB-D frame to the network input.

Training, evaluation and the service all call :func:`preprocess` (training through
:func:`prepare` with an augmenting matrix), so a model never sees inputs made another way.

The default view is the centred square of the frame's short side, resized to the network input:
a robot has no ground truth to centre a crop on, and a tabletop camera is aimed at its
workspace, so the object is found wherever it lies in that square. An ``roi`` narrows the view.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

__all__ = [
    "MAX_SUPPORT_DEGREE",
    "MISSING_DEPTH",
    "OBJECT_HEIGHT_M",
    "InputSpec",
    "ObjectView",
    "Prepared",
    "RandomAffine",
    "depth_channel",
    "frame_square",
    "missing_depth_channel",
    "object_roi",
    "prepare",
    "preprocess",
    "rgb_channels",
    "served_roi",
    "stack_input",
    "view_matrix",
]

CHANNEL_SETS = {4: ("r", "g", "b", "depth"), 3: ("r", "g", "b"), 1: ("depth",)}

# The depth channel of a training sample that has no depth (an RGB-only crop, or an RGB-D sample
# whose depth is dropped): the channel's floor, "a full depth range below the support", over the
# whole view. 0 would claim a flat, empty table, and the network would learn that objects it can
# see in colour stand on nothing; -1 everywhere is no height profile a real frame makes under an
# object, so the network can learn it as "depth unknown: read the colour". Served frames always
# carry depth; this value never reaches the service.
MISSING_DEPTH = -1.0
# Above 6 the fitted surface starts to follow objects a tenth of the view wide instead of passing under them.
MAX_SUPPORT_DEGREE = 6
OBJECT_HEIGHT_M = 0.015  # above the fitted support: an object, not the support fit's residual (model card)


@dataclass(frozen=True)
class InputSpec:
    """What the network expects; written into the ONNX metadata so serving never hard-codes it."""

    size: int = 224
    in_channels: int = 4
    depth_range_m: float = 0.15
    width_scale: float = 100.0
    # Total degree of the polynomial support surface that depth is measured against (models
    # before 1.3 carry no such field and were trained on 2; see _support_surface).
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


def view_matrix(frame_shape: tuple[int, int], size: int, roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Frame -> input matrix for the centred square of the frame (or of ``roi = x, y, w, h``)."""
    h, w = frame_shape
    x, y, rw, rh = roi if roi is not None else (0, 0, w, h)
    side = min(rw, rh) if roi is None else max(rw, rh)
    s = size / side
    cx, cy = x + rw / 2, y + rh / 2
    return np.array([[s, 0, size / 2 - s * cx], [0, s, size / 2 - s * cy]], dtype=np.float64)


@dataclass(frozen=True)
class ObjectView:
    """A view chosen from the frame's own depth: the square around what stands on the support.

    The default view shows a Cornell object 30-60 input px wide (0.47 input px per frame px). This
    one is a square of the frame's short side / ``zoom`` centred on the median of the pixels more
    than ``min_height_m`` above a degree-``support_degree`` support fit, counting only blobs that do
    not touch the view's border: those are the surroundings (a wall, the floor past the table's
    edge), not something on the table. Zoom 1.2 (served) and 1.4 both lie inside the training zoom
    augmentation (0.8-1.4), so a model trained on the default view has seen objects at those sizes;
    1.2 scored best on objects the models never saw (model card, "Object view"). Degree 4 because a
    quadratic leaves the table itself 1-2 cm "up" on Cornell's range depth (the view then centres
    on the table's ridge: measured in the model card).
    """

    zoom: float = 1.2
    min_height_m: float = OBJECT_HEIGHT_M
    support_degree: int = 4
    min_area_px: int = 20  # of the default 224 px view: smaller blobs are depth noise

    def __post_init__(self) -> None:
        if self.zoom < 1 or self.min_height_m <= 0 or self.min_area_px < 1:
            raise ValueError(f"invalid object view {self}: zoom must be >= 1, height and area positive")
        InputSpec(support_degree=self.support_degree)  # the same degree check as a model's input


def object_roi(depth: np.ndarray, view: ObjectView, centred: bool = False) -> tuple[int, int, int, int]:
    """The ``roi`` (x, y, w, h in frame pixels) of :class:`ObjectView`.

    Centred on the frame when nothing stands out (sunglasses lie less than 1.5 cm high) or when
    ``centred`` asks for it (the same scale without the choice: the benchmark's ablation).
    """
    frame_h, frame_w = depth.shape
    cx, cy = frame_w / 2, frame_h / 2
    if not centred:
        spec = InputSpec(support_degree=view.support_degree)
        m = view_matrix(depth.shape, spec.size)
        standing = (depth_channel(depth, spec, m) * spec.depth_range_m > view.min_height_m).astype(np.uint8)
        _, labels, stats, _ = cv2.connectedComponentsWithStats(standing, connectivity=8)
        x, y, w, h, area = (stats[1:, k] for k in range(5))
        inside = (x > 0) & (y > 0) & (x + w < spec.size) & (y + h < spec.size) & (area >= view.min_area_px)
        ys, xs = np.nonzero(np.isin(labels, 1 + np.flatnonzero(inside)))
        if len(xs):
            cx, cy = cv2.invertAffineTransform(m) @ [float(np.median(xs)), float(np.median(ys)), 1.0]
    side = round(min(frame_h, frame_w) / view.zoom)
    x0 = int(np.clip(round(cx - side / 2), 0, frame_w - side))
    y0 = int(np.clip(round(cy - side / 2), 0, frame_h - side))
    return x0, y0, side, side


def frame_square(frame_shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """The ``roi`` of the default view (:func:`view_matrix` without one): the centred short-side square."""
    h, w = frame_shape
    side = min(h, w)
    return (w - side) // 2, (h - side) // 2, side, side


def _monomials(degree: int) -> list[tuple[int, int]]:
    """``(i, j)`` powers of ``u**i * v**j`` up to total ``degree``: 1, u, v, u^2, uv, v^2, ..."""
    return [(i, t - i) for t in range(degree + 1) for i in range(t, -1, -1)]


@functools.lru_cache(maxsize=16)
def _fit_basis(n: int, step: int, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """The monomials at the fit's sample points and the powers of the axis for evaluating the fit.

    Cached per view size and degree: numpy's integer powers of arrays cost more than the fit itself.
    """
    axis = np.linspace(-1.0, 1.0, n, dtype=np.float64)
    v, u = np.meshgrid(axis[::step], axis[::step], indexing="ij")
    powers = _monomials(degree)
    basis = np.stack([u**i * v**j for i, j in powers], axis=-1).reshape(-1, len(powers))
    axis_powers = axis[:, None] ** np.arange(degree + 1)[None, :]
    basis.flags.writeable = axis_powers.flags.writeable = False
    return basis, axis_powers


def _support_surface(depth: np.ndarray, degree: int = 2, step: int = 4, rounds: int = 4) -> np.ndarray | None:
    """Robust polynomial fit (total ``degree``) of the dominant surface (the table) under the view.

    A tilted table spans tens of centimetres of depth across a frame while objects stand a few
    centimetres proud of it; subtracting the fitted surface turns depth into height above the
    support, which is what says where an object is and what shape it has, whatever the camera's
    tilt or distance. Trimmed least squares: pixels far from the current fit (the objects, the
    floor beyond the table's edge) are dropped before the next round.

    Why the degree is a parameter: a plane is nearly linear in Z-depth, but depth given as range
    along each ray (Cornell's) bends a plane into a bowl whose quartic part a quadratic cannot
    follow. On Cornell frames a quadratic leaves a ridge of about +-2 cm across the table, as tall
    as sunglasses or a marker (model card, "Support surface").
    """
    powers = _monomials(degree)
    basis, pw = _fit_basis(depth.shape[0], step, degree)
    z = depth[::step, ::step].astype(np.float64).reshape(-1)
    keep = np.isfinite(z)
    enough = max(12, 2 * len(powers))
    if keep.sum() < enough:
        return None
    for _ in range(rounds):
        a = basis[keep]
        # The normal equations: ~50x faster than lstsq on 3,136 points, and as exact here.
        coef = np.linalg.solve(a.T @ a + 1e-9 * np.eye(len(powers)), a.T @ z[keep])
        residual = z - basis @ coef
        spread = np.median(np.abs(residual[keep])) * 1.4826
        keep = np.isfinite(z) & (np.abs(residual) < max(2.5 * spread, 0.004))
        if keep.sum() < enough:
            return None
    # Evaluated as (powers of v) @ C @ (powers of u)^T: two small matrix products, not n*n monomials.
    c = np.zeros((degree + 1, degree + 1))
    for (i, j), k in zip(powers, coef, strict=True):
        c[j, i] = k
    return (pw @ c @ pw.T).astype(np.float32)


def _normalise_depth(depth: np.ndarray, spec: InputSpec) -> np.ndarray:
    """Height above the fitted support surface, in units of ``depth_range_m``, clipped to [-1, 1]."""
    holes = ~np.isfinite(depth)
    surface = None if holes.all() else _support_surface(depth, spec.support_degree)
    if surface is None:
        return np.zeros_like(depth, dtype=np.float32)
    out = np.clip((surface - depth) / spec.depth_range_m, -1.0, 1.0).astype(np.float32)
    if holes.any():
        out[holes] = 0.0
        out = cv2.inpaint(out, holes.astype(np.uint8), 3, cv2.INPAINT_NS)
    return out


def rgb_channels(rgb: np.ndarray, spec: InputSpec, to_input: np.ndarray) -> list[np.ndarray]:
    """The colour planes of the view, in [0, 1] less their frame mean (indifferent to exposure)."""
    n = spec.size
    view = cv2.warpAffine(rgb, to_input, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # cv2.mean is ~100x faster than numpy's strided per-channel mean on an (n*n, 3) array.
    mean = np.asarray(cv2.mean(view)[:3], dtype=np.float32)
    return list(cv2.split((view.astype(np.float32) - mean) * np.float32(1 / 255)))


def depth_channel(depth: np.ndarray, spec: InputSpec, to_input: np.ndarray) -> np.ndarray:
    """The view's height above the support surface; ``depth`` in metres, NaN = hole."""
    n = spec.size
    # NaN holes stay NaN through the bilinear warp, so they are inpainted, not averaged in.
    d = cv2.warpAffine(
        depth.astype(np.float32, copy=False), to_input, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return _normalise_depth(d, spec)


def missing_depth_channel(spec: InputSpec) -> np.ndarray:
    return np.full((spec.size, spec.size), MISSING_DEPTH, np.float32)


def prepare(rgb: np.ndarray, depth: np.ndarray, spec: InputSpec, to_input: np.ndarray) -> Prepared:
    """Warp ``rgb`` (uint8 RGB) and ``depth`` (metres, NaN = hole) into a normalised network input."""
    channels = rgb_channels(rgb, spec, to_input) if "r" in spec.channels else []
    if "depth" in spec.channels:
        channels.append(depth_channel(depth, spec, to_input))
    return stack_input(channels, to_input)


def stack_input(channels: list[np.ndarray], to_input: np.ndarray) -> Prepared:
    return Prepared(np.ascontiguousarray(np.stack(channels), dtype=np.float32), np.asarray(to_input, np.float64))


def served_roi(
    depth: np.ndarray, roi: tuple[int, int, int, int] | None, view: ObjectView | None
) -> tuple[int, int, int, int] | None:
    """What the network is shown: the caller's ``roi``, else the object view, else (None) the frame's square."""
    if roi is not None or view is None:
        return roi
    return object_roi(depth, view)


def preprocess(
    rgb: np.ndarray,
    depth: np.ndarray,
    spec: InputSpec,
    roi: tuple[int, int, int, int] | None = None,
    view: ObjectView | None = None,
) -> Prepared:
    return prepare(rgb, depth, spec, view_matrix(depth.shape, spec.size, served_roi(depth, roi, view)))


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
