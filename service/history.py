"""What the service answered lately, in bounded memory: latency of recent detections, recent frames.

Both feed the operator's page. The latency window is always on (a few KiB of floats); the frame
store is opt-in (``GRASP_RECENT_FRAMES``) because it keeps pictures of the robot's workspace, and
it keeps small JPEG thumbnails only. Only where the service also keeps a dataset
(``GRASP_DATASET_DIR``, which an operator labels frames for) does it hold the colour and depth of
the newest ``FULL_FRAMES`` of them, so a recent frame can be labelled and saved.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import cv2
import numpy as np

from service.detector import Detection
from service.overlay import data_url, encode, overlay_image

__all__ = ["LatencyWindow", "RecentFrames"]

THUMBNAIL_WIDTH = 240
THUMBNAIL_JPEG_QUALITY = 80
FULL_FRAMES = 8  # at most this many whole frames (~2 MB each at 640 x 480) for labelling


class LatencyWindow:
    """The last ``size`` end-to-end detection latencies, for p50/p99 and budget misses at a glance.

    Prometheus histograms hold the full record; this answers "how is it doing right now" without a
    Prometheus server on the robot's network.
    """

    def __init__(self, size: int = 1000) -> None:
        self._ms: deque[float] = deque(maxlen=size)
        self.size = size

    def add(self, total_ms: float) -> None:
        self._ms.append(total_ms)

    def stats(self, budget_ms: float) -> dict[str, float | int | None]:
        values = np.fromiter(self._ms, dtype=np.float64)
        empty = values.size == 0
        return {
            "window": self.size,
            "count": int(values.size),
            "p50_ms": None if empty else float(np.percentile(values, 50)),
            "p99_ms": None if empty else float(np.percentile(values, 99)),
            "max_ms": None if empty else float(values.max()),
            "misses": int((values > budget_ms).sum()),
            "budget_ms": budget_ms,
        }


def thumbnail(det: Detection, width: int = THUMBNAIL_WIDTH) -> str:
    """The overlay (heatmap + grasps), shrunk to ``width`` pixels, as a JPEG data URI."""
    image = overlay_image(det, heatmap=True)
    h, w = image.shape[:2]
    size = (width, max(1, round(h * width / w)))
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    jpeg = encode(small, ".jpg", (cv2.IMWRITE_JPEG_QUALITY, THUMBNAIL_JPEG_QUALITY))
    return data_url(jpeg, "image/jpeg")


class RecentFrames:
    """The last ``capacity`` frames answered by ``/detect``: a thumbnail and the answer's numbers.

    ``add`` runs in worker threads (after the response was sent), so the store is locked.
    """

    def __init__(self, capacity: int, keep_frames: bool = False) -> None:
        self.capacity = capacity
        self._items: deque[dict] = deque(maxlen=max(capacity, 1))
        self._frames: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=min(max(capacity, 1), FULL_FRAMES))
        self.keep_frames = keep_frames and capacity > 0
        self._lock = threading.Lock()
        self._next_id = 1

    @property
    def enabled(self) -> bool:
        return self.capacity > 0

    def add(self, det: Detection, answer: dict) -> None:
        """Keep ``answer`` (the JSON body that was sent) with a thumbnail of ``det``."""
        if not self.enabled:
            return
        record = {**answer, "time": time.time(), "thumbnail": thumbnail(det)}
        with self._lock:
            record["id"] = self._next_id
            self._next_id += 1
            self._items.append(record)
            if self.keep_frames:
                self._frames.append((record["id"], det.rgb, det.depth))

    def frame(self, frame_id: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The colour (RGB) and depth (metres, NaN = none) of a recent frame still held whole, else None."""
        with self._lock:
            return next(((rgb, depth) for k, rgb, depth in self._frames if k == frame_id), None)

    def items(self) -> list[dict]:
        """Newest first."""
        with self._lock:
            return list(reversed(self._items))
