"""Image-wise and object-wise k-fold splits.

Image-wise: a seeded shuffle of scenes. Object-wise: whole objects are dealt to folds, so no object
(in any pose) is on both sides; the object of each Cornell scene comes from
``models/data/cornell_objects.csv``, never from file order.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from models.datasets import Scene

__all__ = ["Fold", "SplitKind", "k_fold", "train_validation"]

SplitKind = Literal["image", "object"]


@dataclass(frozen=True)
class Fold:
    index: int
    train: tuple[int, ...]
    test: tuple[int, ...]


def _groups(scenes: Sequence[Scene], kind: SplitKind) -> list[list[int]]:
    if kind == "image":
        return [[i] for i in range(len(scenes))]
    if kind != "object":
        raise ValueError(f"split kind must be 'image' or 'object', got {kind!r}")
    missing = [s.name for s in scenes if s.object_id is None]
    if missing:
        raise ValueError(
            f"object-wise split needs an object id for every scene; none for {missing[:5]}"
            f"{' ...' if len(missing) > 5 else ''} (add them to models/data/cornell_objects.csv)"
        )
    by_object: dict[str, list[int]] = defaultdict(list)
    for i, s in enumerate(scenes):
        by_object[s.object_id].append(i)
    return [by_object[k] for k in sorted(by_object)]


def _deal(groups: list[list[int]], k: int, rng: np.random.Generator) -> list[list[int]]:
    """Shuffle groups, then give each to the currently smallest fold (balanced scene counts)."""
    if len(groups) < k:
        raise ValueError(f"cannot make {k} folds from {len(groups)} groups")
    folds: list[list[int]] = [[] for _ in range(k)]
    for g in (groups[i] for i in rng.permutation(len(groups))):
        min(folds, key=len).extend(g)
    return [sorted(f) for f in folds]


def k_fold(scenes: Sequence[Scene], kind: SplitKind, k: int = 5, seed: int = 0) -> list[Fold]:
    folds = _deal(_groups(scenes, kind), k, np.random.default_rng(seed))
    everything = set(range(len(scenes)))
    return [Fold(i, tuple(sorted(everything - set(f))), tuple(f)) for i, f in enumerate(folds)]


def train_validation(
    scenes: Sequence[Scene], indices: Sequence[int], kind: SplitKind, fraction: float, seed: int = 0
) -> tuple[list[int], list[int]]:
    """Carve a validation part out of ``indices`` with the same grouping as the test split.

    Checkpoints are chosen on this part, never on the test fold.
    """
    if fraction <= 0:
        return list(indices), []
    subset = [scenes[i] for i in indices]
    groups = _groups(subset, kind)
    rng = np.random.default_rng(seed + 1)
    order = rng.permutation(len(groups))
    want = max(1, round(fraction * len(subset)))
    val: list[int] = []
    for g in order:
        if len(val) >= want:
            break
        val.extend(groups[g])
    val_set = {indices[i] for i in val}
    return [i for i in indices if i not in val_set], sorted(val_set)
