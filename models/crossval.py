"""k-fold cross-validation: one training run per fold, each judged once on its own test fold."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

from models.datasets import cornell_objects
from models.training.config import TrainConfig
from models.training.loop import train

__all__ = ["crossval"]


def _fold_row(cfg: TrainConfig, summary: dict, objects: dict[str, str]) -> dict[str, object]:
    """A fold's test result, with the objects behind its scenes: failures are read by object."""
    return {
        "fold": cfg.fold,
        **summary["test"],
        "best_step": summary["best_step"],
        "train_seconds": round(summary["train_seconds"], 1),
        "test_objects": sorted({objects[n] for n in summary["test_scenes"] if n in objects}),
        "failed_objects": [objects.get(n) for n in summary["test"]["failed"]],
    }


def _same_recipe(cfg: TrainConfig, summary: dict) -> None:
    """A finished fold is reused only if it was trained with the recipe asked for now.

    Otherwise a rerun with one flag changed would silently pool old folds with new ones. Keys a
    summary lacks are options added after it was written, which then had their default value.
    """
    stored = summary["config"]
    wanted = json.loads(json.dumps(cfg.to_dict()))  # tuples become lists, as in the stored JSON
    was = {**{f.name: f.default for f in fields(TrainConfig)}, **stored}
    differ = {k: (was[k], v) for k, v in wanted.items() if k not in ("out", "data", "resume") and was[k] != v}
    if Path(stored["data"]).resolve() != Path(cfg.data).resolve():
        differ["data"] = (stored["data"], str(cfg.data))
    if differ:
        raise ValueError(f"{cfg.out} was trained with another recipe (stored, asked): {differ}")


def crossval(configs: Sequence[TrainConfig], out: Path, command: str | None = None) -> dict[str, object]:
    """Train every fold (resuming finished ones from their summary) and pool the test results."""
    folds = []
    for cfg in configs:
        done = Path(cfg.out) / "summary.json"
        summary = json.loads(done.read_text()) if done.exists() else {}
        if "test" in summary:
            _same_recipe(cfg, summary)
        folds.append(summary if "test" in summary else train(cfg))
    if not all(folds):  # another rank of a torchrun: rank 0 pools and writes the report
        return {}
    n = sum(f["test"]["n"] for f in folds)
    correct = sum(f["test"]["correct"] for f in folds)
    objects = cornell_objects()
    report = {
        "command": command,
        "split": configs[0].split,
        "folds": [_fold_row(c, f, objects) for c, f in zip(configs, folds, strict=True)],
        "n": n,
        "correct": correct,
        "accuracy": correct / n if n else 0.0,
        "fold_accuracies": [f["test"]["accuracy"] for f in folds],
        "train_seconds": sum(f["train_seconds"] for f in folds),
    }
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "crossval.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
