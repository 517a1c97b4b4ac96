"""Few-shot fine-tuning, leave-one-object-out: does `grasp finetune` on 1-2 scenes of a new object help?

Every base model here is a training run that never trained on the object: a cross-validation
fold's ``final.pt`` (its test-fold objects) or a full run's (its validation objects). For each such
object with more scenes than shots, the first ``k`` scenes (sorted by name) are the user's
labelled frames and its other scenes are the test; the fine-tune never sees a test scene. Beside
the object's own gain, two costs are measured with the same base and fine-tune: the other objects
the base never trained on (the run's other held-out scenes) and the objects it did train on
(its training scenes: forgetting). Replayed scenes are the base run's own training scenes, so no
held-out object leaks in.

Rows are written as they finish and are skipped when found, so a cut run continues:

    python -m benchmarks.few_shot --runs runs/cv-1.2-s0/fold0 runs/a-rgbd --out benchmarks/results/few_shot.json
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
from models.datasets import DEFAULT_CORNELL_ROOT, Scene, cornell_objects, load_cornell
from models.evaluation import evaluate
from models.finetune import FinetuneConfig, add_recipe_flags, finetune, recipe_options

SUFFIXES = ("r.png", "d.tiff", "cpos.txt")
PARTS = ("same_object", "other_unseen", "trained_on")


def _linked(root: Path, names: Sequence[str], dest: Path) -> Path:
    """A folder in the Cornell layout holding (links to) just these scenes, as a user would lay them out."""
    dest.mkdir(parents=True)
    for name in names:
        for suffix in SUFFIXES:
            src = next(root.rglob(f"{name}{suffix}"))
            (dest / src.name).symlink_to(src.resolve())
    return dest


def _score(predictor: TorchPredictor, scenes: Sequence[Scene]) -> list[int]:
    return [int(s.correct) for s in evaluate(predictor, scenes).scenes]


def _unseen(summary: dict) -> list[str]:
    return summary["test_scenes"] or summary["val_scenes"]


def _cases(runs: Sequence[Path], objects: dict[str, str], shots: Sequence[int]):
    """(run, summary, object, its scenes, k) for each object the first run holding it out never saw."""
    taken: set[str] = set()
    for run in runs:
        summary = json.loads((run / "summary.json").read_text())
        held: dict[str, list[str]] = defaultdict(list)
        for name in _unseen(summary):
            held[objects[name]].append(name)
        for obj, names in sorted(held.items()):
            if obj in taken:
                continue
            taken.add(obj)
            for k in shots:
                if len(names) > k:
                    yield run, summary, obj, sorted(names), k


def run_case(
    run: Path,
    summary: dict,
    obj: str,
    names: list[str],
    k: int,
    root: Path,
    by_name: dict[str, Scene],
    recipe: FinetuneConfig,
) -> dict[str, object]:
    """One fine-tune from ``run`` on ``k`` scenes of ``obj`` (files under ``root``), scored against its base."""
    base = TorchPredictor.from_checkpoint(run / "final.pt")
    shots, rest = names[:k], names[k:]
    others = [n for n in _unseen(summary) if n not in names]
    seen = summary["train_scenes"]
    parts = dict(zip(PARTS, (rest, others, seen), strict=True))
    with tempfile.TemporaryDirectory() as tmp:
        data = _linked(root, shots, Path(tmp) / "mine")
        replay = _linked(root, seen, Path(tmp) / "replay") if recipe.replay is not None else None
        cfg = replace(recipe, data=data, out=Path(tmp) / "run", base=run / "final.pt", replay=replay)
        t0 = time.perf_counter()
        finetune(cfg)
        seconds = time.perf_counter() - t0
        tuned = TorchPredictor.from_checkpoint(Path(tmp) / "run" / "model.pt")
        row: dict[str, object] = {"run": str(run), "object": obj, "shots": shots, "test": rest}
        for part, scenes in parts.items():
            chosen = [by_name[n] for n in scenes]
            row[part] = {"n": len(chosen), "base": sum(_score(base, chosen)), "tuned": sum(_score(tuned, chosen))}
    row["seconds"] = round(seconds, 1)
    return row


def _key(row: dict) -> str:
    return f"{row['object']}:{len(row['shots'])}"


def table(rows: Sequence[dict]) -> str:
    """Markdown: one line per object and shot count, then the sums."""
    header = "| object | shots | object's other scenes: base -> tuned | other unseen objects | trained-on | s |"
    ordered = sorted(rows, key=lambda r: (len(r["shots"]), r["object"]))
    lines = [TableRow(len(r["shots"]), [r["object"], str(len(r["shots"]))], r, r["seconds"]) for r in ordered]
    return change_table(header, PARTS, lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="training runs with final.pt and summary.json")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--out", type=Path, required=True, help="results JSON (rows are added to it)")
    p.add_argument("--shots", type=int, nargs="+", default=[1, 2])
    add_recipe_flags(p)
    p.add_argument("--objects", nargs="+", help="only these objects")
    args = p.parse_args(argv)
    options = recipe_options(args)
    # data, out and base are set per case
    recipe = FinetuneConfig(data=Path(), out=Path(), replay=None if args.no_replay else args.data, workers=0, **options)
    variant = f"steps={args.steps} lr={args.lr} freeze={args.freeze} replay={'no' if args.no_replay else 'yes'}"
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    rows = results.setdefault(variant, [])
    done = {_key(r) for r in rows}
    by_name = {s.name: s for s in load_cornell(args.data)[0]}
    for run, summary, obj, names, k in _cases(args.runs, cornell_objects(), args.shots):
        if f"{obj}:{k}" in done or (args.objects and obj not in args.objects):
            continue
        rows.append(run_case(run, summary, obj, names, k, args.data, by_name, recipe))
        print(json.dumps(rows[-1]), flush=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"## {variant}\n\n{table(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
