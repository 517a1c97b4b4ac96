"""Colour and depth frames of one stamp paired, and the newest pair handed from the reading thread to the loop.

A camera's two streams arrive apart and either may drop a frame; the bridge answers the newest
complete pair only (a stale frame is worth nothing to a moving robot).
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict
from dataclasses import dataclass

from service.ros2.messages import CompressedImage, Image

__all__ = ["Frame", "FramePairer", "Newest", "Pair"]

Frame = Image | CompressedImage


def _stamp(msg: Frame) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


class FramePairer:
    """Colour and depth frames matched by stamp; each side keeps its newest ``keep`` unmatched ones.

    A frame pushed out unmatched is counted as unpaired (the other camera stream dropped its twin).
    """

    def __init__(self, keep: int = 5) -> None:
        self.keep = keep
        self._waiting: dict[str, OrderedDict[tuple[int, int], Frame]] = {
            "colour": OrderedDict(),
            "depth": OrderedDict(),
        }
        self.unpaired = 0

    def add(self, side: str, msg: Frame) -> tuple[Frame, Frame] | None:
        """``side`` is ``colour`` or ``depth``; the (colour, depth) pair once both of a stamp are in."""
        other = self._waiting["depth" if side == "colour" else "colour"]
        twin = other.pop(_stamp(msg), None)
        if twin is not None:
            return (msg, twin) if side == "colour" else (twin, msg)
        mine = self._waiting[side]
        mine[_stamp(msg)] = msg
        while len(mine) > self.keep:
            mine.popitem(last=False)
            self.unpaired += 1
        return None


@dataclass(frozen=True)
class Pair:
    """A colour and depth frame of one stamp, as the reading thread completed it."""

    colour: Frame
    depth: Frame
    receive_s: float  # the colour's source timestamp to the pair complete (same-host clocks)
    paired_at: float  # time.perf_counter() when it was complete


class Newest:
    """A one-slot mailbox between the reading thread and the event loop: a new pair replaces a waiting one."""

    def __init__(self) -> None:
        self._item: Pair | None = None
        self._ready = asyncio.Event()
        self.replaced = 0

    def put(self, item: Pair) -> None:  # on the event loop (call_soon_threadsafe)
        if self._item is not None:
            self.replaced += 1
        self._item = item
        self._ready.set()

    async def get(self) -> Pair:
        await self._ready.wait()
        self._ready.clear()
        item, self._item = self._item, None
        return item  # type: ignore[return-value]
