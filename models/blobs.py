"""Blobs of a mask: the parts that stand alone, the largest part, holes filled, boxes.

Shared by everything that finds things on a table in a mask of height or colour: the object view,
the glance at a whole frame, the objects an answer is dealt over, and the composites' tables.
A blob that touches the mask's edge is the surroundings (a wall, the floor past the table's edge),
not a thing on the table.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["blob_boxes", "filled", "inner_blobs", "largest_part"]


def inner_blobs(mask: np.ndarray, min_area: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 8-connected blobs of ``mask``: their label map, whether each label is kept (at least
    ``min_area`` pixels and not touching the edge; never label 0, the background) and OpenCV's
    per-label stats."""
    _, parts, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    h, w = mask.shape
    x, y, bw, bh, area = (stats[:, k] for k in range(5))
    keep = (area >= min_area) & (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    keep[0] = False
    return parts, keep, stats


def largest_part(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected part of ``mask`` (uint8 0/1; all zero if there is none)."""
    n, parts, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4)
    if n < 2:
        return np.zeros(mask.shape, np.uint8)
    return (parts == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)


def filled(mask: np.ndarray) -> np.ndarray:
    """``mask`` with its holes filled: what stands on a table leaves a hole in its support."""
    out = np.zeros(mask.shape, np.uint8)
    outline, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, outline, -1, 1, cv2.FILLED)
    return out


def blob_boxes(mask: np.ndarray, min_area: int) -> list[tuple[int, int, int, int]]:
    """Boxes (x0, y0, x1, y1) of the blobs :func:`inner_blobs` keeps."""
    _, keep, stats = inner_blobs(mask, min_area)
    return [(int(x), int(y), int(x + bw), int(y + bh)) for x, y, bw, bh, _ in stats[keep]]
