"""Graceful stop: on SIGTERM/SIGINT, drain in-flight requests, then let uvicorn close, and exit 0.

Order on the first signal: readiness turns 503 at once and new frames are refused with 503 +
``Retry-After`` while the listener stays open; once no request is in flight (or
``shutdown_timeout_s`` has passed) uvicorn closes the listener (new connections are refused) and
finishes whatever is left within the rest of that bound. A second signal closes the listener at
once (what is in flight keeps the rest of the bound); a second Ctrl-C (SIGINT) quits without waiting.

uvicorn re-raises the signal it caught after serving, so a SIGTERM'd process would end by that
signal (exit 143); here the signal is handled and ``grasp serve`` returns 0.
"""

from __future__ import annotations

import logging
import signal
import time
from types import FrameType

import uvicorn

from service.state import ServiceState

__all__ = ["GracefulServer"]

log = logging.getLogger(__name__)

# Never less than this for uvicorn's own wait, so a request that just ended can still be flushed.
_MIN_CLOSE_S = 0.5


class GracefulServer(uvicorn.Server):
    def __init__(self, config: uvicorn.Config, state: ServiceState) -> None:
        super().__init__(config)
        self.state = state
        self._deadline: float | None = None
        self._logged = False

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        # A signal handler: only plain assignments here (no locks, no logging, no event loop calls).
        if self._deadline is not None:  # second signal: close the listener now
            self.config.timeout_graceful_shutdown = max(self._deadline - time.monotonic(), _MIN_CLOSE_S)
            self.should_exit = True
            self.force_exit = self.force_exit or sig == signal.SIGINT
            return
        self._deadline = time.monotonic() + self.state.settings.shutdown_timeout_s
        self.state.stopping = True
        self.state.ready = False
        self.state.not_ready_reason = "shutting down"

    async def on_tick(self, counter: int) -> bool:
        if self._deadline is not None and not self._logged:
            self._logged = True
            self.state.metrics.ready.set(0)
            log.info("shutting down: draining %d request(s) in flight", self.state.in_flight)
        if self._deadline is not None and not self.should_exit:
            left = self._deadline - time.monotonic()
            if self.state.in_flight == 0 or left <= 0:
                self.config.timeout_graceful_shutdown = max(left, _MIN_CLOSE_S)
                self.should_exit = True
        return await super().on_tick(counter)
