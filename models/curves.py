"""Training curves as a picture: loss, fit and validation accuracy against optimiser steps.

``python -m models.curves RUN [RUN ...] --out PNG`` reads each run's ``history.json`` (written at
every validation, so a run can be drawn while it trains) and puts the runs side by side. A RUN may
also be a recorded JSON file, a history list or a training summary holding one, so runs whose
directories are gone (``runs/`` is not kept) can still be drawn; ``LABEL=RUN`` names a column.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["plot_runs"]

_ACCURACIES = (
    ("train_accuracy", "training scenes (fit)", "-"),
    ("val_accuracy", "RGB-D validation scenes (unseen objects)", "--"),
    ("crop_val_accuracy", "held-out crop scenes, RGB only", ":"),
)


def plot_runs(runs: dict[str, list[dict]], out: Path) -> None:
    """One column per run: loss on top, the accuracies below, both against steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(runs), figsize=(5.5 * len(runs), 6.5), sharex="col", squeeze=False)
    for col, (name, history) in enumerate(runs.items()):
        steps = [r["step"] for r in history]
        top, bottom = axes[0][col], axes[1][col]
        top.plot(steps, [r["loss"] for r in history], color="black")
        top.set_yscale("log")
        top.set_title(name)
        top.set_ylabel("training loss (mean since last point)")
        for key, label, style in _ACCURACIES:
            points = [(r["step"], r[key]) for r in history if key in r]
            if points:
                bottom.plot(*zip(*points, strict=True), style, marker=".", label=label)
        bottom.set_ylim(0, 1.02)
        bottom.set_xlabel("optimiser step")
        bottom.set_ylabel("top-1 rectangle-metric accuracy")
        bottom.grid(alpha=0.3)
        bottom.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _history(where: Path) -> list[dict]:
    """The validation records of a run directory, a recorded history list or a training summary."""
    path = where / "history.json" if where.is_dir() else where
    if not path.exists():
        raise ValueError(f"{path} does not exist (is {where} a run directory or a history file?)")
    recorded = json.loads(path.read_text())
    history = recorded.get("history") if isinstance(recorded, dict) else recorded
    if not isinstance(history, list) or not all(isinstance(r, dict) and "step" in r for r in history):
        raise ValueError(f"{path} holds no history (a list of records with a step)")
    return history


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.curves", description=__doc__.splitlines()[0])
    parser.add_argument(
        "runs", nargs="+", help="[LABEL=]run directory (with history.json), history JSON or training summary JSON"
    )
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    runs = {}
    for arg in args.runs:
        label, _, where = arg.rpartition("=")
        try:
            runs[label or Path(where).name] = _history(Path(where))
        except (OSError, ValueError) as exc:
            parser.error(str(exc))
    plot_runs(runs, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
