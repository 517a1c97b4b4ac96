"""What part of a frame the network is shown, and at what scale: one choice for evaluation and serving.

A robot has no ground truth to centre a crop on, so every view is chosen from the frame itself:

- ``frame`` (``view=None``): the centred square of the short side, resized to 224 (1.2.0's view;
  training shows the network this square, augmented by rotation, zoom 0.8-1.4 and shifts);
- ``roi``: the square around the request's region of interest;
- :class:`ObjectView`: the square of the short side / 1.2 around what stands on the support
  (1.3.0's view: objects 1.2x larger, inside the training zoom);
- :class:`TableView`: the whole frame at the object view's scale, one input of about twice the
  pixels (the network is fully convolutional; the sides are multiples of its stride, 8);
- :class:`ClutterView` (served): the object view when everything on the table fits in its square,
  else the table view, so one object is answered exactly as by the object view and several
  objects apart are all seen at the scale the network knows.

``plan_view`` makes the choice; the service makes it in two halves (:func:`plan_from_depth` on
the depth's thread while the colour decodes, then :func:`refine_with_colour`), with the same
functions, so both give the same plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from models.blobs import inner_blobs
from models.glance import Box, Glance, glance, unlike_the_table
from models.preprocess import InputSpec, depth_channel
from models.signature import STRIDE
from models.support import OBJECT_HEIGHT_M, VIEW_SUPPORT_DEGREE

__all__ = [
    "VIEW_NAMES",
    "ClutterView",
    "ObjectView",
    "TableView",
    "View",
    "ViewPlan",
    "frame_square",
    "object_roi",
    "plan_from_depth",
    "plan_view",
    "refine_with_colour",
    "table_plan",
    "view_matrix",
    "view_named",
]


def view_matrix(frame_shape: tuple[int, int], size: int, roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Frame -> input matrix for the centred square of the frame (or of ``roi = x, y, w, h``)."""
    h, w = frame_shape
    x, y, rw, rh = roi if roi is not None else (0, 0, w, h)
    side = min(rw, rh) if roi is None else max(rw, rh)
    s = size / side
    cx, cy = x + rw / 2, y + rh / 2
    return np.array([[s, 0, size / 2 - s * cx], [0, s, size / 2 - s * cy]], dtype=np.float64)


def frame_square(frame_shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """The ``roi`` of the default view (:func:`view_matrix` without one): the centred short-side square."""
    h, w = frame_shape
    side = min(h, w)
    return (w - side) // 2, (h - side) // 2, side, side


@dataclass(frozen=True)
class ObjectView:
    """A view chosen from the frame's own depth: the square around what stands on the support.

    The default view shows a Cornell object 30-60 input px wide (0.47 input px per frame px). This
    one is a square of the frame's short side / ``zoom`` centred on the median of the pixels more
    than ``min_height_m`` above a degree-``support_degree`` support fit, counting only blobs that do
    not touch the view's border: those are the surroundings (a wall, the floor past the table's
    edge), not something on the table. Zoom 1.2 (served) and 1.4 both lie inside the training zoom
    augmentation (0.8-1.4), so a model trained on the default view has seen objects at those sizes;
    1.2 scored best on objects the models never saw (docs/measurements.md, "Object view"). The degree is
    :data:`models.support.VIEW_SUPPORT_DEGREE`'s (a quadratic would centre the view on the table's ridge).
    """

    zoom: float = 1.2
    min_height_m: float = OBJECT_HEIGHT_M
    support_degree: int = VIEW_SUPPORT_DEGREE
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
        standing = depth_channel(depth, spec, m) * spec.depth_range_m > view.min_height_m
        parts, keep, _ = inner_blobs(standing, view.min_area_px)
        ys, xs = np.nonzero(keep[parts])
        if len(xs):
            cx, cy = cv2.invertAffineTransform(m) @ [float(np.median(xs)), float(np.median(ys)), 1.0]
    side = round(min(frame_h, frame_w) / view.zoom)
    x0 = int(np.clip(round(cx - side / 2), 0, frame_w - side))
    y0 = int(np.clip(round(cy - side / 2), 0, frame_h - side))
    return x0, y0, side, side


@dataclass(frozen=True)
class TableView:
    """The whole frame at the object view's scale: ``zoom`` x the scale of the frame's square."""

    zoom: float = ObjectView.zoom

    def __post_init__(self) -> None:
        if self.zoom <= 0:
            raise ValueError(f"invalid table view {self}: zoom must be positive")


@dataclass(frozen=True)
class ClutterView:
    """The object view where everything on the table fits in its square, else the table view.

    "Everything" is what a low-resolution glance at the whole frame finds on the support: blobs
    standing more than 1.5 cm up (not touching the frame's edge) and, for flat objects that depth
    cannot tell from the table (sunglasses, goggles), patches whose colour differs from the
    table's by more than ``colour_distance`` (CIELAB) inside the table's outline. A textured or
    cluttered table only makes the table view more likely: it covers everything, at twice the
    cost of one object view.
    """

    object: ObjectView = field(default_factory=ObjectView)
    table: TableView = field(default_factory=TableView)
    colour_distance: float = 30.0
    min_area_px: int = 300  # frame pixels: smaller patches are noise, not objects
    margin_px: int = 8  # frame pixels every thing must lie inside the object view's square by

    def __post_init__(self) -> None:
        if self.colour_distance <= 0 or self.min_area_px < 1 or self.margin_px < 0:
            raise ValueError(f"invalid clutter view {self}")


View = ObjectView | TableView | ClutterView | None


@dataclass(frozen=True)
class ViewPlan:
    """The input the network is given: which view chose it, the frame pixels it covers, its
    frame -> input matrix and its (H, W)."""

    source: str  # "roi" | "object" | "table" | "frame"
    roi: tuple[int, int, int, int]  # x, y, w, h in frame pixels
    to_input: np.ndarray
    shape: tuple[int, int]

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, ViewPlan)
            and (self.source, self.roi, self.shape) == (other.source, other.roi, other.shape)
            and np.array_equal(self.to_input, other.to_input)
        )

    __hash__ = None  # type: ignore[assignment]


def _square_plan(
    source: str, frame_shape: tuple[int, int], size: int, roi: tuple[int, int, int, int] | None
) -> ViewPlan:
    shown = roi if roi is not None else frame_square(frame_shape)
    return ViewPlan(source, shown, view_matrix(frame_shape, size, roi), (size, size))


def table_plan(frame_shape: tuple[int, int], size: int, view: TableView) -> ViewPlan:
    """The whole frame, centred in an input whose sides are the next multiples of :data:`STRIDE`."""
    h, w = frame_shape
    s = size * view.zoom / min(h, w)
    in_w, in_h = (math.ceil(n * s / STRIDE) * STRIDE for n in (w, h))
    m = np.array([[s, 0, in_w / 2 - s * w / 2], [0, s, in_h / 2 - s * h / 2]], dtype=np.float64)
    return ViewPlan("table", (0, 0, w, h), m, (in_h, in_w))


def _fits(boxes: list[Box], roi: tuple[int, int, int, int], margin: int) -> bool:
    x, y, w, h = roi
    return all(
        x0 >= x + margin and y0 >= y + margin and x1 <= x + w - margin and y1 <= y + h - margin
        for x0, y0, x1, y1 in boxes
    )


def plan_from_depth(
    depth: np.ndarray, spec: InputSpec, view: View = None, roi: tuple[int, int, int, int] | None = None
) -> tuple[ViewPlan, Glance | None]:
    """The plan the depth alone decides; for a :class:`ClutterView` also its glance, which
    :func:`refine_with_colour` needs."""
    if roi is not None:
        return _square_plan("roi", depth.shape, spec.size, roi), None
    if view is None:
        return _square_plan("frame", depth.shape, spec.size, None), None
    if isinstance(view, TableView):
        return table_plan(depth.shape, spec.size, view), None
    if isinstance(view, ObjectView):
        return _square_plan("object", depth.shape, spec.size, object_roi(depth, view)), None
    seen = glance(depth, view.object.support_degree, view.object.min_height_m, view.min_area_px)
    square = object_roi(depth, view.object)
    if not _fits(seen.standing, square, view.margin_px):
        return table_plan(depth.shape, spec.size, view.table), seen
    return _square_plan("object", depth.shape, spec.size, square), seen


def refine_with_colour(plan: ViewPlan, seen: Glance | None, rgb: np.ndarray, view: View, spec: InputSpec) -> ViewPlan:
    """The table view instead of the object view when flat things that differ in colour from the
    table lie outside the object view's square."""
    if seen is None or plan.source != "object" or not isinstance(view, ClutterView):
        return plan
    if _fits(unlike_the_table(seen, rgb, view.colour_distance, view.min_area_px), plan.roi, view.margin_px):
        return plan
    return table_plan(rgb.shape[:2], spec.size, view.table)


VIEW_NAMES = ("clutter", "object", "table", "frame")


def view_named(name: str, zoom: float = ObjectView.zoom, any_size: bool = True) -> View:
    """A view by its served name (``GRASP_VIEW``, ``grasp evaluate --view``) for a model that takes
    any input size or only its square.

    Without any size the whole table cannot be shown: ``clutter`` is then the object view, and
    ``table`` is refused.
    """
    if name not in VIEW_NAMES:
        raise ValueError(f"unknown view {name!r}: expected one of {VIEW_NAMES}")
    obj, table = ObjectView(zoom=zoom), TableView(zoom=zoom)
    if name == "table" and not any_size:
        raise ValueError("the table view needs a model file of any input size (grasp export without --fixed-size)")
    if name == "clutter":
        return ClutterView(object=obj, table=table) if any_size else obj
    return {"object": obj, "table": table, "frame": None}[name]


def plan_view(
    depth: np.ndarray,
    spec: InputSpec,
    view: View = None,
    roi: tuple[int, int, int, int] | None = None,
    rgb: np.ndarray | None = None,
) -> ViewPlan:
    """The served choice of input for one frame (``rgb`` lets a :class:`ClutterView` see flat things)."""
    plan, seen = plan_from_depth(depth, spec, view, roi)
    return plan if rgb is None else refine_with_colour(plan, seen, rgb, view, spec)
