"""What one running app holds: settings, the engine, readiness, the limiter and its metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

from service.engine import OnnxEngine
from service.history import LatencyWindow, RecentFrames
from service.imageio import FrameLimits
from service.limiter import Limiter
from service.metrics import Metrics
from service.settings import Settings

__all__ = ["ServiceState"]


@dataclass
class ServiceState:
    settings: Settings
    metrics: Metrics
    engine: OnnxEngine | None = None
    limiter: Limiter | None = None
    ready: bool = False
    not_ready_reason: str = "model is loading"
    latency: LatencyWindow = field(default_factory=LatencyWindow)
    recent: RecentFrames = field(default_factory=lambda: RecentFrames(0))

    @property
    def limits(self) -> FrameLimits:
        s = self.settings
        return FrameLimits(max_pixels=s.max_pixels, max_side=s.max_side, min_side=s.min_side)
