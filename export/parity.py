"""Does the ONNX file compute what the checkpoint computes, on real preprocessed frames?"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from models.datasets import Scene
from models.geometry import DecodeParams, Grasp
from models.pipeline import Predictor, detect_batch
from models.preprocess import Prepared
from models.signature import OUTPUT_NAMES
from models.views import ObjectView, View

__all__ = ["ParityReport", "compare"]


@dataclass(frozen=True)
class ParityReport:
    max_abs: dict[str, float]
    grasps_identical: int
    frames: int

    def ok(self, tolerance: float = 1e-4) -> bool:
        return all(v <= tolerance for v in self.max_abs.values()) and self.grasps_identical == self.frames


def compare(
    reference: Predictor, candidate: Predictor, scenes: Sequence[Scene], top_k: int = 5, view: View = ObjectView()
) -> ParityReport:
    """Per-head max |difference| of the raw maps and whether the decoded top-k grasps are the same,
    on the inputs ``view`` makes (the table view checks a file that takes any input size)."""
    frames = [(s.rgb, s.depth) for s in scenes]
    params = DecodeParams(top_k=top_k)
    ref = detect_batch(reference, frames, params, view)
    cand = detect_batch(candidate, frames, params, view)
    max_abs = dict.fromkeys(OUTPUT_NAMES, 0.0)
    same = 0
    for (r_ref, prepared, m_ref, _), (r_cand, _, m_cand, _) in zip(ref, cand, strict=True):
        g_ref, g_cand = r_ref.grasps, r_cand.grasps
        for name, a, b in zip(OUTPUT_NAMES, m_ref, m_cand, strict=True):
            max_abs[name] = max(max_abs[name], float(np.abs(a - b).max()))
        same += len(g_ref) == len(g_cand) and all(
            _same_or_tied(a, b, m_ref[0], prepared) for a, b in zip(g_ref, g_cand, strict=True)
        )
    return ParityReport(max_abs, same, len(scenes))


def _same_or_tied(ref: Grasp, cand: Grasp, ref_quality: np.ndarray, prepared: Prepared, tie: float = 1e-5) -> bool:
    """The same grasp, or another pixel of a plateau the reference scores the same.

    A well-trained network saturates quality at ~1.0 over a few pixels; 1e-6 of float noise then
    picks another pixel of the same flat top: a grasp of equal decoded quality, on a pixel where the
    reference's own quality map equals the value under its pick.
    """
    if np.allclose(ref.corners(), cand.corners(), atol=1e-2):
        return True
    h, w = ref_quality.shape
    values = []
    for g in (ref, cand):
        x, y = (prepared.to_input @ [*g.center, 1.0]).round().astype(int)
        if not (0 <= x < w and 0 <= y < h):
            return False
        values.append(float(ref_quality[y, x]))
    return abs(ref.quality - cand.quality) <= tie and abs(values[0] - values[1]) <= tie
