"""Bounded admission: a few frames run, a few wait, the rest are told to come back (503)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from service.errors import Busy

__all__ = ["Limiter"]


class Limiter:
    """``concurrency`` slots and a waiting room of ``queue``; nothing beyond that is accepted.

    A robot wants a fast "no" it can act on (skip the frame, retry) rather than an answer about a
    frame that is seconds old, so an over-full service refuses at once instead of queueing.
    """

    def __init__(self, concurrency: int, queue: int, timeout_s: float) -> None:
        self._slots = asyncio.Semaphore(concurrency)
        self._capacity = concurrency + queue
        self._timeout = timeout_s
        self.pending = 0

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        if self.pending >= self._capacity:
            raise Busy(f"service is at capacity ({self._capacity} frames running or queued)")
        self.pending += 1
        try:
            try:
                await asyncio.wait_for(self._slots.acquire(), self._timeout)
            except TimeoutError:
                raise Busy(f"no free slot within {self._timeout:g} s") from None
            try:
                yield
            finally:
                self._slots.release()
        finally:
            self.pending -= 1
