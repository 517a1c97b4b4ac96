"""The picture of one detection: the frame, optionally the quality map under it, the square the
network was shown (thin white), the objects found (orange boxes, numbered as the answer's
``object``), the grasps on top.

One function for the ``/detect/overlay`` PNG and the recent-frame thumbnails, so the operator's
page shows the same drawing whichever way a frame reached it.
"""

from __future__ import annotations

import base64

import cv2
import numpy as np

from models.drawing import PREDICTED, draw_grasps, quality_heatmap
from service.detector import Detection

__all__ = ["data_url", "encode", "overlay_image", "overlay_png"]


VIEW_COLOUR = (255, 255, 255)
OBJECT_COLOUR = (0, 190, 255)


def overlay_image(det: Detection, heatmap: bool) -> np.ndarray:
    """RGB frame of ``det`` with its grasps drawn (and the quality map blended under them).

    The view is drawn because an object outside it cannot be grasped: an operator looking at a
    miss should see at once whether the network saw the object at all.
    """
    image = quality_heatmap(det.rgb, det.maps[0], det.prepared.to_frame()) if heatmap else det.rgb
    image = np.ascontiguousarray(image).copy()
    x, y, w, h = det.view.roi
    cv2.rectangle(image, (x, y), (x + w - 1, y + h - 1), VIEW_COLOUR, 1)
    for k, (bx, by, bw, bh) in enumerate(det.ranked.boxes):
        cv2.rectangle(image, (bx, by), (bx + bw - 1, by + bh - 1), OBJECT_COLOUR, 1)
        cv2.putText(image, str(k), (bx + 2, by + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.5, OBJECT_COLOUR, 1, cv2.LINE_AA)
    return draw_grasps(image, det.grasps, PREDICTED)


def encode(image: np.ndarray, ext: str = ".png", params: tuple[int, ...] = ()) -> bytes:
    """Encode an RGB image (``.png`` or ``.jpg``); raises rather than answering an empty body."""
    ok, data = cv2.imencode(ext, cv2.cvtColor(image, cv2.COLOR_RGB2BGR), list(params))
    if not ok:
        raise RuntimeError(f"{ext} encoding of the overlay failed")
    return data.tobytes()


def overlay_png(det: Detection, heatmap: bool) -> bytes:
    """The overlay of ``det`` as PNG bytes: what ``/detect/overlay`` answers and ``/detect`` embeds on request."""
    return encode(overlay_image(det, heatmap))


def data_url(data: bytes, media_type: str) -> str:
    """``data:`` URL of an encoded image, which a page shows without a second request."""
    return f"data:{media_type};base64," + base64.b64encode(data).decode("ascii")
