"""onnxruntime execution providers, in one place: TensorRT (fp16, engine + timing cache), CUDA, CPU.

The order comes from settings. A provider this onnxruntime build lacks is skipped with a warning
and the next one is used, unless it is the ``required`` one: then start-up fails loudly instead of
quietly running a Jetson on its CPU.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import onnxruntime as ort

__all__ = ["PROVIDER_NAMES", "ProviderConfig", "ProviderPlan", "resolve_providers"]

log = logging.getLogger(__name__)

PROVIDER_NAMES = {
    "tensorrt": "TensorrtExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "cpu": "CPUExecutionProvider",
}


@dataclass(frozen=True)
class ProviderConfig:
    """Execution-provider settings; ``service.settings.Settings`` fills it from the environment."""

    order: tuple[str, ...] = ("tensorrt", "cuda", "cpu")
    required: str | None = None
    trt_fp16: bool = True
    trt_cache_dir: Path = Path.home() / ".cache" / "grasp" / "tensorrt"
    trt_workspace_bytes: int = 2 << 30
    cuda_device_id: int = 0

    def __post_init__(self) -> None:
        unknown = [p for p in (*self.order, self.required or "cpu") if p not in PROVIDER_NAMES]
        if unknown:
            raise ValueError(f"unknown execution provider(s) {unknown}; choose from {sorted(PROVIDER_NAMES)}")
        if not self.order:
            raise ValueError("at least one execution provider is needed")
        if self.required is not None and self.required not in self.order:
            raise ValueError(f"required provider {self.required!r} is not in the provider order {list(self.order)}")
        if self.trt_workspace_bytes < 1 << 20:
            raise ValueError(f"TensorRT workspace of {self.trt_workspace_bytes} bytes is too small (>= 1 MiB)")


@dataclass(frozen=True)
class ProviderPlan:
    """What to hand to ``InferenceSession``, and what was left out and why."""

    providers: list[tuple[str, dict[str, str]]]
    skipped: list[str]


def _options(name: str, cfg: ProviderConfig) -> dict[str, str]:
    if name == "tensorrt":
        cache = str(cfg.trt_cache_dir)
        return {
            "trt_fp16_enable": str(cfg.trt_fp16),
            "trt_engine_cache_enable": "True",
            "trt_engine_cache_path": cache,
            "trt_timing_cache_enable": "True",
            "trt_timing_cache_path": cache,
            "trt_max_workspace_size": str(cfg.trt_workspace_bytes),
        }
    if name == "cuda":
        return {"device_id": str(cfg.cuda_device_id)}
    return {}


def resolve_providers(cfg: ProviderConfig, available: Sequence[str] | None = None) -> ProviderPlan:
    """Keep the configured providers this build offers, in order; CPU always ends the list."""
    available = list(ort.get_available_providers() if available is None else available)
    chosen, skipped = [], []
    for name in cfg.order:
        full = PROVIDER_NAMES[name]
        if full in available:
            chosen.append((full, _options(name, cfg)))
            continue
        if name == cfg.required:
            raise RuntimeError(f"required execution provider {full} is not available (this build has {available})")
        skipped.append(f"{full} is not available in this onnxruntime build; falling back to the next provider")
    if not any(p == PROVIDER_NAMES["cpu"] for p, _ in chosen):
        chosen.append((PROVIDER_NAMES["cpu"], {}))
    for msg in skipped:
        log.warning(msg)
    if chosen[0][0] == PROVIDER_NAMES["tensorrt"]:
        cfg.trt_cache_dir.mkdir(parents=True, exist_ok=True)
        log.warning(
            "TensorRT: the first run builds an engine for this model and device (minutes on a Jetson); "
            "it is cached in %s and later starts take seconds",
            cfg.trt_cache_dir,
        )
    return ProviderPlan(chosen, skipped)
