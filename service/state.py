"""What one running app holds: settings, the engine, readiness, the limiter, its metrics, in-flight requests."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from models.views import TableView, View, table_plan, view_named
from service.dataset import SceneStore
from service.engine import OnnxEngine
from service.history import LatencyWindow, RecentFrames
from service.imageio import FrameLimits
from service.limiter import Limiter
from service.metrics import Metrics
from service.settings import Settings

if TYPE_CHECKING:  # service.swap imports this module
    from service.swap import ModelSwapper

__all__ = ["ARRIVED_BEFORE_STOP", "ServiceState", "served_view"]

# Set in each HTTP request's ASGI scope by the guard middleware: the request arrived before any stop,
# so a graceful stop waits for it and still runs its frame.
ARRIVED_BEFORE_STOP = "grasp.arrived_before_stop"


def served_view(settings: Settings, any_size: bool) -> View:
    """``GRASP_VIEW`` as a view of :mod:`models.views` for a model file that takes any input size or not."""
    return view_named(settings.view, settings.view_zoom, any_size)


@dataclass
class ServiceState:
    settings: Settings
    metrics: Metrics
    engine: OnnxEngine | None = None
    limiter: Limiter | None = None
    ready: bool = False  # warmed and taking new frames (False again once a stop is asked)
    warmed: bool = False
    not_ready_reason: str = "model is loading"
    latency: LatencyWindow = field(default_factory=LatencyWindow)
    recent: RecentFrames = field(default_factory=lambda: RecentFrames(0))
    stopping: bool = False  # set by the first SIGTERM/SIGINT (service/shutdown.py)
    dataset: SceneStore | None = None  # GRASP_DATASET_DIR's scenes; None: the dataset is off
    swapper: ModelSwapper | None = None  # set by create_app
    in_flight: int = 0  # HTTP requests being answered, counted by the guard middleware

    @property
    def limits(self) -> FrameLimits:
        s = self.settings
        return FrameLimits(max_pixels=s.max_pixels, max_side=s.max_side, min_side=s.min_side)

    def view(self, engine: OnnxEngine) -> View:
        """How frames sent without an ``roi`` are looked at (``GRASP_VIEW``) by ``engine``'s model.

        A file that takes only 224 x 224 inputs cannot be shown the whole table: clutter then falls
        back to the object view (start-up says so); ``table`` needs a file of any size (checked at start).
        """
        return served_view(self.settings, engine.any_size)

    def warmup_shapes(self, engine: OnnxEngine) -> list[tuple[int, int]]:
        """The input shapes this service will run: the square views and, where the view may show the
        whole table, the table view of a ``GRASP_WARMUP_FRAME`` frame."""
        size = engine.info.spec.size
        view = self.view(engine)
        table = view if isinstance(view, TableView) else getattr(view, "table", None)
        if table is None:
            return [(size, size)]
        width, height = self.settings.warmup_frame
        return [(size, size), table_plan((height, width), size, table).shape]
