"""k-fold cross-validation: one training run per fold, each judged once on its own test fold."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from models.training import TrainConfig, train

__all__ = ["crossval"]


def crossval(configs: Sequence[TrainConfig], out: Path) -> dict[str, object]:
    """Train every fold (resuming finished ones from their summary) and pool the test results."""
    folds = []
    for cfg in configs:
        done = Path(cfg.out) / "summary.json"
        summary = json.loads(done.read_text()) if done.exists() else {}
        folds.append(summary if "test" in summary else train(cfg))
    n = sum(f["test"]["n"] for f in folds)
    correct = sum(f["test"]["correct"] for f in folds)
    report = {
        "split": configs[0].split,
        "folds": [
            {"fold": c.fold, **f["test"], "best_epoch": f["best_epoch"]} for c, f in zip(configs, folds, strict=True)
        ],
        "n": n,
        "correct": correct,
        "accuracy": correct / n if n else 0.0,
        "fold_accuracies": [f["test"]["accuracy"] for f in folds],
        "train_seconds": sum(f["train_seconds"] for f in folds),
    }
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "crossval.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
