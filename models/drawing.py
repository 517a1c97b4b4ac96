"""Pictures of grasps for people: overlays on a frame and grids of scenes (numpy + OpenCV)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from models.geometry import Grasp

__all__ = ["draw_grasps", "grid", "quality_heatmap"]

TRUTH = (0, 200, 0)
PREDICTED = (230, 40, 40)
OPENING = (255, 210, 0)


def draw_grasps(
    rgb: np.ndarray, grasps: Sequence[Grasp], color: tuple[int, int, int], thickness: int = 2
) -> np.ndarray:
    """Draw rectangles on a copy of ``rgb`` (RGB order); the opening edges are drawn brighter.

    The two jaw edges (corner 1->2 and 3->0) are where the fingers close, so they stand out.
    """
    out = np.ascontiguousarray(rgb).copy()
    for g in grasps:
        pts = np.round(g.corners()).astype(np.int32)
        cv2.polylines(out, [pts], True, color, thickness, cv2.LINE_AA)
        cv2.line(out, tuple(pts[1]), tuple(pts[2]), OPENING, thickness, cv2.LINE_AA)
        cv2.line(out, tuple(pts[3]), tuple(pts[0]), OPENING, thickness, cv2.LINE_AA)
    return out


def quality_heatmap(rgb: np.ndarray, quality: np.ndarray, to_frame: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """Blend the quality map, warped back into frame pixels, over the frame."""
    h, w = rgb.shape[:2]
    q = cv2.warpAffine(np.asarray(quality, np.float32), to_frame, (w, h), flags=cv2.INTER_LINEAR)
    heat = cv2.applyColorMap(np.clip(q * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_JET)
    heat = cv2.cvtColor(heat, cv2.COLOR_BGR2RGB)
    weight = (alpha * np.clip(q, 0, 1))[..., None]
    return (rgb * (1 - weight) + heat * weight).astype(np.uint8)


def grid(tiles: Sequence[np.ndarray], columns: int = 6, tile: int = 256) -> np.ndarray:
    """Square tiles in rows; a short last row is padded with black."""
    if not tiles:
        raise ValueError("grid needs at least one tile")
    cells = [cv2.resize(t, (tile, tile), interpolation=cv2.INTER_AREA) for t in tiles]
    cells += [np.zeros_like(cells[0])] * (-len(cells) % columns)
    rows = [np.hstack(cells[i : i + columns]) for i in range(0, len(cells), columns)]
    return np.vstack(rows)
