"""Does the ONNX file compute what the checkpoint computes, on real preprocessed frames?"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from models.datasets import Scene
from models.geometry import DecodeParams
from models.pipeline import Predictor, detect_batch
from service.engine import OUTPUTS

__all__ = ["ParityReport", "compare"]


@dataclass(frozen=True)
class ParityReport:
    max_abs: dict[str, float]
    grasps_identical: int
    frames: int

    def ok(self, tolerance: float = 1e-4) -> bool:
        return all(v <= tolerance for v in self.max_abs.values()) and self.grasps_identical == self.frames


def compare(reference: Predictor, candidate: Predictor, scenes: Sequence[Scene], top_k: int = 5) -> ParityReport:
    """Per-head max |difference| of the raw maps and whether the decoded top-k grasps are the same."""
    frames = [(s.rgb, s.depth) for s in scenes]
    params = DecodeParams(top_k=top_k)
    ref = detect_batch(reference, frames, params)
    cand = detect_batch(candidate, frames, params)
    max_abs = dict.fromkeys(OUTPUTS, 0.0)
    same = 0
    for (g_ref, _, m_ref), (g_cand, _, m_cand) in zip(ref, cand, strict=True):
        for name, a, b in zip(OUTPUTS, m_ref, m_cand, strict=True):
            max_abs[name] = max(max_abs[name], float(np.abs(a - b).max()))
        same += len(g_ref) == len(g_cand) and all(
            np.allclose(a.corners(), b.corners(), atol=1e-2) for a, b in zip(g_ref, g_cand, strict=True)
        )
    return ParityReport(max_abs, same, len(scenes))
