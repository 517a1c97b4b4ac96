"""Which model file is faster on *this* machine: measured, not guessed from CPU flags.

INT8 pays off on some CPUs and not others, and the same CPU measured 0.71x and 1.28x at different
moments (docs/measurements.md, "Measured on another CPU"): only a timing taken here, with the files side by
side, says which to serve. Files are timed in interleaved rounds (each file in turn, each round),
so a burst of CPU steal slows all of them alike and their ratio stays meaningful.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from service.engine import OnnxEngine

__all__ = ["FileSpeed", "compare_files", "interleaved_ms"]


def interleaved_ms(
    runners: dict[Hashable, Callable[[], object]],
    rounds: int,
    per_round: int = 1,
    warmup: int = 1,
    progress: str | None = None,
) -> dict[Hashable, list[float]]:
    """Milliseconds of each call, the runners taken in turn each round, so a burst of CPU steal
    slows all of them alike and their ratios stay meaningful; each is warmed up first.
    ``progress``: a bar of that name over the rounds."""
    for run in runners.values():
        for _ in range(warmup):
            run()
    samples: dict[Hashable, list[float]] = {name: [] for name in runners}
    for _ in tqdm(range(rounds), desc=progress, unit="round", disable=progress is None):
        for name, run in runners.items():
            for _ in range(per_round):
                t0 = time.perf_counter()
                run()
                samples[name].append((time.perf_counter() - t0) * 1e3)
    return samples


@dataclass(frozen=True)
class FileSpeed:
    path: Path
    quantization: str | None  # None: a float file
    shape: tuple[int, int]  # the input's (H, W)
    p50_ms: float
    p90_ms: float


def compare_files(
    paths: Sequence[Path],
    shapes: Sequence[tuple[int, int]],
    provider: str = "cpu",
    rounds: int = 20,
    per_round: int = 3,
    progress: str | None = None,
) -> list[FileSpeed]:
    """Each file's network time on inputs of each ``shape`` (the views a request brings), interleaved."""
    engines = {p: OnnxEngine.from_path(p, providers=[provider]) for p in paths}
    runners = {}
    for path, e in engines.items():
        for h, w in shapes:
            x = np.zeros((e.fixed_batch or 1, e.info.spec.in_channels, h, w), np.float32)
            runners[(path, (h, w))] = lambda e=e, x=x: e.predict(x)
    samples = interleaved_ms(runners, rounds, per_round, warmup=3, progress=progress)
    return [
        FileSpeed(path, engines[path].quantization, shape, *(float(v) for v in np.percentile(s, [50, 90])))
        for (path, shape), s in samples.items()
    ]
