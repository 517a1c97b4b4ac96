"""Teach it your objects: k labelled scenes of each new object, one fine-tune, judged on their other scenes.

The protocol a robot's operator follows (README, "Teach it your objects"): label a few frames of
each object the model gets wrong, keep them in the service's dataset, fine-tune on the dataset's
archive with ``grasp finetune``'s defaults, swap the result in. Here every base is a training run
that never saw those objects (a cross-validation fold's ``final.pt`` and its test objects, or a full
run and its carve-out): the first ``k`` scenes (by name) of *every* such object go into one
dataset, written by the service's own store (:class:`service.dataset.SceneStore`, the files
``/dataset/archive`` holds), and one fine-tune learns them all at once. Scored on:

- **the objects' other scenes** (never trained on);
- **other unseen objects**: the Jacquard scenes, which no base and no fine-tune saw (does teaching
  some objects cost the ones nobody labelled?);
- **the base's training scenes** (forgetting).

Rows are written as they finish and skipped when found, so a cut run continues:

    python -m benchmarks.teach --runs runs/r1/fold0 runs/r1/fold1 --shots 1 3 --out benchmarks/results/teach.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from benchmarks.tuning_table import TableRow, change_table
from models.checkpoint import TorchPredictor
from models.datasets import (
    DEFAULT_CORNELL_ROOT,
    DEFAULT_JACQUARD_ROOT,
    Scene,
    cornell_objects,
    load_cornell,
    load_jacquard,
)
from models.evaluation import evaluate
from models.finetune import FinetuneConfig, add_recipe_flags, finetune, recipe_options
from service.dataset import SceneStore

__all__ = ["run_case", "table"]

PARTS = ("other_scenes", "other_objects", "trained_on")


def _unseen_by_object(summary: dict, objects: dict[str, str]) -> dict[str, list[str]]:
    held: dict[str, list[str]] = defaultdict(list)
    for name in summary["test_scenes"] or summary["val_scenes"]:
        held[objects[name]].append(name)
    return {obj: sorted(names) for obj, names in sorted(held.items())}


def _store(scenes: Sequence[Scene], root: Path) -> Path:
    """The scenes as the service's dataset keeps them (Cornell layout, cneg included)."""
    store = SceneStore(root, max_scenes=len(scenes))
    for s in scenes:
        store.add(s.rgb, s.depth, [g.corners() for g in s.grasps], [g.corners() for g in s.negatives])
    return root


def _correct(predictor: TorchPredictor, scenes: Sequence[Scene]) -> int:
    return evaluate(predictor, scenes).correct


def run_case(
    run: Path,
    k: int,
    by_name: dict[str, Scene],
    unlabelled: Sequence[Scene],
    recipe: FinetuneConfig,
    replay: Path | None,
) -> dict:
    """One fine-tune from ``run`` on ``k`` scenes of each object it never saw; scored against its base."""
    summary = json.loads((run / "summary.json").read_text())
    held = _unseen_by_object(summary, cornell_objects())
    shots = [n for names in held.values() if len(names) > k for n in names[:k]]
    rest = [n for names in held.values() if len(names) > k for n in names[k:]]
    seen = [by_name[n] for n in summary["train_scenes"]]
    base = TorchPredictor.from_checkpoint(run / "final.pt")
    with tempfile.TemporaryDirectory() as tmp:
        data = _store([by_name[n] for n in shots], Path(tmp) / "dataset")
        cfg = replace(recipe, data=data, out=Path(tmp) / "run", base=run / "final.pt", replay=replay)
        t0 = time.perf_counter()
        finetune(cfg)
        seconds = time.perf_counter() - t0
        tuned = TorchPredictor.from_checkpoint(Path(tmp) / "run" / "model.pt")
        others = [by_name[n] for n in rest]
        return {
            "run": str(run),
            "shots": k,
            "objects": sorted(o for o, names in held.items() if len(names) > k),
            "labelled": shots,
            "other_scenes": {"n": len(others), "base": _correct(base, others), "tuned": _correct(tuned, others)},
            "other_objects": {
                "n": len(unlabelled),
                "base": _correct(base, unlabelled),
                "tuned": _correct(tuned, unlabelled),
            },
            "trained_on": {"n": len(seen), "base": _correct(base, seen), "tuned": _correct(tuned, seen)},
            "seconds": round(seconds, 1),
        }


def table(rows: Sequence[dict]) -> str:
    """Markdown: one line per run and shot count, then the sums per shot count."""
    header = "| run | shots | objects | their other scenes | other unseen objects (Jacquard) | trained-on | s |"
    ordered = sorted(rows, key=lambda r: (r["shots"], r["run"]))
    return change_table(
        header,
        PARTS,
        [
            TableRow(r["shots"], [Path(r["run"]).name, str(r["shots"]), str(len(r["objects"]))], r, r["seconds"])
            for r in ordered
        ],
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="training runs with final.pt and summary.json")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT, help="unseen objects nobody labels")
    p.add_argument("--out", type=Path, required=True, help="results JSON (rows are added to it)")
    p.add_argument("--shots", type=int, nargs="+", default=[1, 3])
    add_recipe_flags(p)
    args = p.parse_args(argv)
    options = recipe_options(args)
    # data, out, base and replay are set per case
    recipe = FinetuneConfig(data=Path(), out=Path(), replay=None, workers=0, **options)
    variant = " ".join(f"{k}={v}" for k, v in options.items()) + (" replay=no" if args.no_replay else "")
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    rows = results.setdefault(variant, [])
    done = {(r["run"], r["shots"]) for r in rows}
    by_name = {s.name: s for s in load_cornell(args.data)[0]}
    unlabelled = load_jacquard(args.jacquard)[0]
    for run in args.runs:
        for k in args.shots:
            if (str(run), k) in done:
                continue
            with tempfile.TemporaryDirectory() as replay:
                linked = None if args.no_replay else _link_training_scenes(run, args.data, Path(replay))
                rows.append(run_case(run, k, by_name, unlabelled, recipe, linked))
            print(json.dumps(rows[-1]), flush=True)
            _save_row(args.out, variant, rows[-1])
    print(f"## {variant}\n\n{table(rows)}")
    return 0


def _save_row(out: Path, variant: str, row: dict) -> None:
    """Add one row to the file as it is now, so runs of other variants writing it meanwhile keep theirs."""
    results = json.loads(out.read_text()) if out.exists() else {}
    results.setdefault(variant, []).append(row)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(out)


def _link_training_scenes(run: Path, root: Path, folder: Path) -> Path:
    """The base's own training scenes as a replay folder of links, so no held-out object leaks in."""
    summary = json.loads((run / "summary.json").read_text())
    for name in summary["train_scenes"]:
        for suffix in ("r.png", "d.tiff", "cpos.txt", "cneg.txt"):
            src = next(root.rglob(f"{name}{suffix}"), None)
            if src is not None:
                (folder / src.name).symlink_to(src.resolve())
    return folder


if __name__ == "__main__":
    raise SystemExit(main())
