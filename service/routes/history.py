"""GET /stats/latency (recent p50/p99 against the budget) and GET /recent (recent frames, opt-in)."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import ApiKey, State
from service.schemas import LatencyStats, RecentOut

router = APIRouter(tags=["history"], dependencies=[ApiKey])


@router.get("/stats/latency", response_model=LatencyStats)
async def latency(state: State) -> LatencyStats:
    """End-to-end latency of the last detections (both endpoints), in memory bounded by ``window``."""
    return LatencyStats(**state.latency.stats(state.settings.budget_ms))


@router.get("/recent", response_model=RecentOut, response_model_exclude_none=True)
async def recent(state: State) -> RecentOut:
    """The last ``GRASP_RECENT_FRAMES`` frames answered by /detect, newest first; empty when off."""
    return RecentOut(capacity=state.recent.capacity, frames=state.recent.items())
