"""The model files this repository ships (``models/weights``): what `grasp serve` loads by default,
what `grasp finetune` starts from, and what the benchmarks time when told nothing else."""

from __future__ import annotations

from pathlib import Path

__all__ = ["SHIPPED_CHECKPOINT", "SHIPPED_INT8", "SHIPPED_ONNX", "WEIGHTS"]

WEIGHTS = Path(__file__).resolve().parent / "weights"
SHIPPED_ONNX = WEIGHTS / "rescnn-cornell.onnx"
SHIPPED_INT8 = WEIGHTS / "rescnn-cornell-int8.onnx"
SHIPPED_CHECKPOINT = WEIGHTS / "rescnn-cornell.pt"
