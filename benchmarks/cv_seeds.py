"""The shipped recipe's object-wise 5-fold accuracy over seeds, as served: mean, spread, failures.

One seed is one estimate; the spread over seeds is what a recipe change has to clear. Each fold's
``final.pt`` (what the recipe keeps) was scored on its run's parts by ``grasp evaluate --run RUN
--view object|frame --json benchmarks/results/object_view/parts/cv-sS-foldK_final_VIEW.json``; the
fold's training summary (``benchmarks/results/cv-1.2-sS/foldK_summary.json``) names its test
scenes. This pools the test scenes of each seed's five folds, reports every seed with all five,
names the ones still missing folds (never pooled: a partial seed would be a different average),
and draws the fold accuracies per seed and view.

    python -m benchmarks.cv_seeds --json benchmarks/results/cv_seeds.json \\
        --png benchmarks/results/cv_seeds.png
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import Counter
from pathlib import Path

from models.datasets import cornell_objects

__all__ = ["fold_result", "markdown", "seed_results", "summarise"]

RESULTS = Path(__file__).resolve().parent / "results"
FOLDS = 5
VIEWS = ("object", "frame")


def fold_result(summary_path: Path, parts_path: Path) -> dict:
    """A fold's test scenes scored from the parts file, checked against its own test count.

    The parts file lists every scene of the run (fit, carve-out and test) with its score; the
    training summary says which ones were the test fold. The count is cross-checked so a parts
    file of another run or fold is refused rather than pooled.
    """
    test = json.loads(summary_path.read_text())["test_scenes"]
    scored = json.loads(parts_path.read_text())
    correct = {s["name"]: s["correct"] for s in scored["scenes"]}
    missing = sorted(set(test) - set(correct))
    if missing:
        raise ValueError(f"{parts_path} does not score test scenes {missing} of {summary_path}")
    failed = sorted(n for n in test if not correct[n])
    expected = scored["parts"]["test"]
    if (expected["n"], expected["correct"]) != (len(test), len(test) - len(failed)):
        raise ValueError(f"{parts_path} scores its test part {expected}, not the {len(test)} scenes of {summary_path}")
    return {"n": len(test), "correct": len(test) - len(failed), "failed": failed, "scenes": sorted(test)}


def _paths(results: Path, seed: int, fold: int, view: str) -> tuple[Path, Path]:
    return (
        results / f"cv-1.2-s{seed}" / f"fold{fold}_summary.json",
        results / "object_view" / "parts" / f"cv-s{seed}-fold{fold}_final_{view}.json",
    )


def seed_results(results: Path, seeds: list[int], view: str) -> tuple[dict[int, list[dict]], dict[int, list[str]]]:
    """Each seed's five folds through ``view``; seeds with a missing file go to the second dict."""
    complete, incomplete = {}, {}
    for seed in seeds:
        paths = [_paths(results, seed, k, view) for k in range(FOLDS)]
        missing = [str(p.relative_to(results)) for pair in paths for p in pair if not p.exists()]
        if missing:
            incomplete[seed] = missing
        else:
            complete[seed] = [fold_result(*pair) for pair in paths]
    return complete, incomplete


def summarise(folds_by_seed: dict[int, list[dict]], objects: dict[str, str]) -> dict:
    """Pooled accuracy per seed, their mean and spread, and the failing objects over all seeds."""
    per_seed = {}
    for seed, folds in folds_by_seed.items():
        n, correct = sum(f["n"] for f in folds), sum(f["correct"] for f in folds)
        per_seed[seed] = {
            "n": n,
            "correct": correct,
            "accuracy": correct / n,
            "fold_accuracy": [f["correct"] / f["n"] for f in folds],
            "failed": [s for f in folds for s in f["failed"]],
            "folds": [
                {
                    "objects": sorted({objects.get(s, s) for s in f["scenes"]}),
                    "correct": f["correct"],
                    "n": f["n"],
                    "failed": {s: objects.get(s, s) for s in f["failed"]},
                }
                for f in folds
            ],
        }
    accuracies = [s["accuracy"] for s in per_seed.values()]
    failures = Counter(objects.get(s, s) for r in per_seed.values() for s in r["failed"])
    return {
        "seeds": per_seed,
        "mean": statistics.fmean(accuracies) if accuracies else None,
        "std": statistics.stdev(accuracies) if len(accuracies) > 1 else None,
        "min": min(accuracies, default=None),
        "max": max(accuracies, default=None),
        "failing_objects": dict(failures.most_common()),
    }


def _plot(by_view: dict[str, dict], out: Path) -> None:
    """Fold accuracies as dots, each seed's pooled accuracy as a bar, one panel per view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(by_view), figsize=(5 * len(by_view), 4), sharey=True, squeeze=False)
    for ax, (view, summary) in zip(axes[0], by_view.items(), strict=True):
        seeds = summary["seeds"]
        for i, r in enumerate(seeds.values()):
            ax.bar(i, r["accuracy"], color="#9ecae1", width=0.6)
            ax.text(i, 0.52, f"{r['correct']}/{r['n']}", ha="center", va="bottom", fontsize=9)
            ax.plot([i] * len(r["fold_accuracy"]), r["fold_accuracy"], "o", color="#08519c", ms=4)
        if summary["mean"] is not None:
            spread = f", sd {summary['std'] * 100:.1f} pt" if summary["std"] is not None else ""
            ax.axhline(summary["mean"], color="k", ls="--", lw=1)
            ax.set_title(f"{view} view: mean {summary['mean'] * 100:.1f} %{spread}")
        ax.set_xticks(range(len(seeds)), [f"seed {s}" for s in seeds])
        ax.set_ylim(0.5, 1.05)
        ax.set_ylabel("top-1 on unseen objects (bars pooled, dots per fold)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def markdown(views: dict[str, dict]) -> str:
    """The per-fold table of docs/measurements.md: a row per seed and fold, a column per view, failures."""
    names = list(views)
    head = ["seed", "fold", "test objects", *(f"{v} view" for v in names), f"failures, {names[0]} view"]
    rows = [head, ["---"] * len(head)]
    for seed, result in views[names[0]]["seeds"].items():
        by_view = [views[v]["seeds"][seed] for v in names]
        for k, fold in enumerate(result["folds"]):
            scores = [f"{r['folds'][k]['correct']}/{fold['n']}" for r in by_view]
            failed = ", ".join(f"`{s}` {o}" for s, o in fold["failed"].items()) or "none"
            rows.append([str(seed), str(k), ", ".join(fold["objects"]), *scores, failed])
        pooled = [f"**{r['correct']}/{r['n']} = {r['accuracy']:.1%}**" for r in by_view]
        rows.append([str(seed), "**all**", "", *pooled, ""])
    return "\n".join("| " + " | ".join(r) + " |" for r in rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=RESULTS, help="the recorded fold summaries and parts files")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--views", nargs="+", choices=VIEWS, default=list(VIEWS))
    p.add_argument("--json", type=Path, help="write the report here")
    p.add_argument("--png", type=Path, help="draw the fold accuracies here")
    p.add_argument("--markdown", type=Path, help="write the per-fold table (docs/measurements.md's) here")
    args = p.parse_args(argv)

    objects = cornell_objects()
    command = " ".join(sys.argv[1:] if argv is None else argv)
    report: dict = {"command": f"python -m benchmarks.cv_seeds {command}".strip(), "views": {}}
    for view in args.views:
        complete, incomplete = seed_results(args.results, args.seeds, view)
        report["views"][view] = {**summarise(complete, objects), "incomplete": incomplete}
    for view, r in report["views"].items():
        line = ", ".join(f"seed {s} {v['correct']}/{v['n']}" for s, v in r["seeds"].items())
        spread = ""
        if r["seeds"]:
            spread = f" mean {r['mean'] * 100:.1f} % (min {r['min'] * 100:.1f}, max {r['max'] * 100:.1f})"
        print(f"{view} view: {line or 'no complete seed'}{spread}; incomplete seeds: {sorted(r['incomplete'])}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    if args.png:
        _plot(report["views"], args.png)
    if args.markdown:
        args.markdown.write_text(markdown(report["views"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
