"""Teach it your objects: k scenes of each new object, labelled by hand or by a robot's tries, one fine-tune.

The protocol a robot's operator follows (README, "Teach it your objects"): label a few frames of
each object the model gets wrong, keep them in the service's dataset, fine-tune on the dataset's
archive with ``grasp finetune``'s defaults, swap the result in. Here every base is a training run
that never saw some objects (a cross-validation fold's ``final.pt`` and its test objects, or a full
run and its carve-out): the first ``k`` scenes (by name) of *every* such object go into one
dataset, written by the service's own store (:class:`service.dataset.SceneStore`, the files
``/dataset/archive`` holds), and one fine-tune learns them all at once.

``--teach cornell`` teaches the run's unseen Cornell objects; ``--teach jacquard`` the Jacquard
objects instead (the run's unseen Cornell scenes are then the other unseen objects). Labels:

- ``drawn``: the scenes' own rectangles, good and failing, as an operator draws them;
- ``outcomes``: no drawing. A simulated robot (:mod:`benchmarks.robot`) makes up to 5 tries at each
  labelled scene with the base served, each the answer's first grasp with the earlier misses
  passed as ``exclude``, judged by the rectangle metric against the scene's labels, stopping at
  the first success; only the outcomes are kept: the success as a positive, the misses as
  negatives (a scene of misses alone has no positive).

One fine-tune (the recipe's weights, ``interpolation`` 1) is scored at every ``--interpolations``
share between base and fine-tune (WiSE-FT, :func:`models.training.blend.interpolate_weights`,
what ``grasp finetune --interpolation`` writes), each a row. Scored on:

- **the objects' other scenes** (never trained on);
- **other unseen objects**: the scenes no base and no fine-tune saw (does teaching some objects
  cost the ones nobody labelled?);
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
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from benchmarks.robot import Detect, Try, attempt, service_detector
from models.checkpoint import TorchPredictor, load_model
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
from models.geometry import grasp_matches
from models.training.blend import interpolate_weights
from service.dataset import SceneStore

__all__ = [
    "Case",
    "as_labels",
    "link_training_scenes",
    "outcomes",
    "run_case",
    "split_case",
    "store_labels",
]

PARTS = ("other_scenes", "other_objects", "trained_on")
TEACH = ("cornell", "jacquard")
LABELS = ("drawn", "outcomes")
MAX_TRIES = 5


@dataclass(frozen=True)
class Case:
    """What one fine-tune is taught and where it is scored (scene names)."""

    teach: str
    objects: list[str]
    labelled: list[str]
    parts: dict[str, list[str]]  # PARTS -> scenes


def _by_object(names: Iterable[str], object_of: dict[str, str]) -> dict[str, list[str]]:
    held: dict[str, list[str]] = defaultdict(list)
    for name in names:
        held[object_of[name]].append(name)
    return {obj: sorted(n) for obj, n in sorted(held.items())}


def unseen_objects(summary: dict, jacquard: Sequence[Scene]) -> dict[str, dict[str, list[str]]]:
    """Objects the run never trained on, each with its scenes by name: ``cornell`` (the run's test or
    validation objects) and ``jacquard``."""
    cornell = _by_object(summary["test_scenes"] or summary["val_scenes"], cornell_objects())
    theirs = {s.name: str(s.object_id) for s in jacquard}
    return {"cornell": cornell, "jacquard": _by_object(theirs, theirs)}


def split_case(summary: dict, teach: str, k: int, jacquard: Sequence[Scene]) -> Case:
    """The first ``k`` scenes of each taught object with more than ``k``; the rest of them, the other
    unseen objects and the base's training scenes to score."""
    unseen = unseen_objects(summary, jacquard)
    (others,) = set(unseen) - {teach}
    other = [n for names in unseen[others].values() for n in names]
    kept = {obj: names for obj, names in unseen[teach].items() if len(names) > k}
    parts = {
        "other_scenes": [n for names in kept.values() for n in names[k:]],
        "other_objects": other,
        "trained_on": list(summary["train_scenes"]),
    }
    return Case(teach, sorted(kept), [n for names in kept.values() for n in names[:k]], parts)


def outcomes(detect: Detect, scenes: Sequence[Scene]) -> list[list[Try]]:
    """The simulated robot's tries at each scene (exclude the misses, up to :data:`MAX_TRIES`)."""
    return [
        attempt(detect, s.rgb, s.depth, lambda g, s=s: grasp_matches(g, s.grasps), MAX_TRIES, "exclude") for s in scenes
    ]


def as_labels(made: Sequence[Sequence[Try]]) -> list[tuple[list, list]]:
    """(good, bad) grasps of each scene's tries: its success, if any, and its misses."""
    return [([t.grasp for t in m if t.success], [t.grasp for t in m if not t.success]) for m in made]


def store_labels(
    scenes: Sequence[Scene], labels: Sequence[tuple[list, list]], root: Path, origin: str = "outcomes"
) -> Path:
    """The scenes as the service's dataset keeps them (Cornell layout, cneg included; ``origin``
    ``outcomes`` as the feedback route writes them, which may have no positive, or ``drawn``); a
    scene with no rectangle at all (no answer to try) has nothing to teach and is left out."""
    store = SceneStore(root, max_scenes=9999)  # added to what is there (rounds of a robot's tries)
    for s, (good, bad) in zip(scenes, labels, strict=True):
        if good or bad:
            record = {"source": "benchmarks.teach", "scene": s.name} if origin == "outcomes" else None
            store.add(s.rgb, s.depth, [g.corners() for g in good], [g.corners() for g in bad], outcomes=record)
    return root


def _correct(predictor: TorchPredictor, scenes: Sequence[Scene]) -> int:
    return evaluate(predictor, scenes).correct


def _labels(kind: str, run: Path, scenes: Sequence[Scene], view: str) -> tuple[list[tuple[list, list]], list]:
    """(good, bad) rectangles per scene, and the robot's tries where they came from outcomes."""
    if kind == "drawn":
        return [(s.grasps, s.negatives) for s in scenes], []
    made = outcomes(service_detector(run / "final.pt", view)[0], scenes)
    return as_labels(made), [[t.success for t in m] for m in made]


def run_case(
    run: Path,
    case: Case,
    labels: str,
    by_name: dict[str, Scene],
    recipe: FinetuneConfig,
    shares: Sequence[float],
    view: str = "clutter",
) -> list[dict]:
    """One fine-tune from ``run`` on the case's labelled scenes; a row per share of its weights."""
    labelled = [by_name[n] for n in case.labelled]
    rectangles, tries = _labels(labels, run, labelled, view)
    base = TorchPredictor.from_checkpoint(run / "final.pt")
    parts = {part: [by_name[n] for n in names] for part, names in case.parts.items()}
    before = {part: _correct(base, scenes) for part, scenes in parts.items()}
    with tempfile.TemporaryDirectory() as tmp:
        data = store_labels(labelled, rectangles, Path(tmp) / "dataset", labels)
        cfg = replace(recipe, data=data, out=Path(tmp) / "run", base=run / "final.pt", interpolation=1.0)
        t0 = time.perf_counter()
        moved = finetune(cfg)["moved"]
        seconds = time.perf_counter() - t0
        tuned, info, _ = load_model(Path(tmp) / "run" / "model.pt")
    weights = {k: v.clone() for k, v in tuned.state_dict().items()}  # the network's own tensors are overwritten below
    rows = []
    for share in shares:
        tuned.load_state_dict(interpolate_weights(base.model.state_dict(), weights, share))
        after = TorchPredictor(tuned, info)
        row = {
            "run": str(run),
            "teach": case.teach,
            "labels": labels,
            "shots": len(case.labelled) // max(1, len(case.objects)),
        }
        row |= {"objects": case.objects, "labelled": case.labelled, "interpolation": share}
        if tries:
            row["tries"] = dict(zip(case.labelled, tries, strict=True))
        for part, scenes in parts.items():
            row[part] = {"n": len(scenes), "base": before[part], "tuned": _correct(after, scenes)}
        rows.append(row | {"moved": moved, "seconds": round(seconds, 1)})
    return rows


def _key(row: dict) -> tuple:
    """What one fine-tune was (rows written before the outcome protocol taught Cornell objects from drawn labels)."""
    return row["run"], row.get("teach", "cornell"), row.get("labels", "drawn"), row["shots"]


def _cell(c: dict) -> str:
    return f"{c['base']}/{c['n']} -> {c['tuned']}/{c['n']}"


def _share(row: dict) -> float:
    return row.get("interpolation", 1.0)  # rows written before the shares were swept: the fine-tune itself


def share_table(rows: Sequence[dict]) -> str:
    """Markdown: one line per protocol (taught objects, labels, shots) and share of the fine-tune's
    weights, then the sums per share over the protocols: where a share pays and what it breaks."""
    header = "| taught | labels | shots | share | their other scenes | other unseen objects | trained-on |"
    lines = [header, "|" + " --- |" * 7]
    ordered = sorted(rows, key=lambda r: (r.get("teach", "cornell"), r.get("labels", "drawn"), r["shots"], _share(r)))
    sums: dict[float, dict[str, list[int]]] = defaultdict(lambda: {p: [0, 0, 0] for p in PARTS})
    for r in ordered:
        cells = [r.get("teach", "cornell"), r.get("labels", "drawn"), str(r["shots"]), str(_share(r))]
        lines.append(f"| {' | '.join(cells + [_cell(r[p]) if p in r else '-' for p in PARTS])} |")
        for p in PARTS:
            for i, k in enumerate(("base", "tuned", "n")):
                sums[_share(r)][p][i] += r[p][k] if p in r else 0
    for share, by_part in sorted(sums.items()):
        cells = [_cell(dict(zip(("base", "tuned", "n"), v, strict=True))) for v in by_part.values()]
        lines.append(f"| **all** | | | **{share}** | {' | '.join(f'**{c}**' for c in cells)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="training runs with final.pt and summary.json")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT, help="unseen objects (Jacquard layout)")
    p.add_argument("--out", type=Path, required=True, help="results JSON (rows are added to it)")
    p.add_argument("--shots", type=int, nargs="+", default=[1, 3])
    p.add_argument("--teach", nargs="+", choices=TEACH, default=["cornell"], help="whose unseen objects are taught")
    p.add_argument("--labels", nargs="+", choices=LABELS, default=["drawn"], help="drawn rectangles or tries' outcomes")
    p.add_argument(
        "--interpolations", type=float, nargs="+", help="shares of the fine-tune scored (default: the recipe's)"
    )
    add_recipe_flags(p)
    args = p.parse_args(argv)
    options = recipe_options(args)
    shares = args.interpolations or [options["interpolation"]]
    # data, out, base and replay are set per case; every share is scored from one fine-tune
    recipe = FinetuneConfig(data=Path(), out=Path(), replay=None, workers=0, **options)
    swept = {k: v for k, v in options.items() if k != "interpolation"}
    variant = " ".join(f"{k}={v}" for k, v in swept.items()) + (" replay=no" if args.no_replay else "")
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    rows = results.setdefault(variant, [])
    done = {_key(r) for r in rows}
    jacquard = load_jacquard(args.jacquard)[0]
    by_name = {s.name: s for s in [*load_cornell(args.data)[0], *jacquard]}
    for run in args.runs:
        summary = json.loads((run / "summary.json").read_text())
        for teach, labels, k in ((t, lab, k) for t in args.teach for lab in args.labels for k in args.shots):
            if (str(run), teach, labels, k) in done:
                continue
            case = split_case(summary, teach, k, jacquard)
            with tempfile.TemporaryDirectory() as replay:
                linked = None if args.no_replay else link_training_scenes(run, args.data, Path(replay))
                made = run_case(run, case, labels, by_name, replace(recipe, replay=linked), shares)
            for row in made:
                print(json.dumps(row), flush=True)
                _save_row(args.out, variant, row)
            rows += made
    print(f"## {variant}\n\n{share_table(rows)}")
    return 0


def _save_row(out: Path, variant: str, row: dict) -> None:
    """Add one row to the file as it is now, so runs of other variants writing it meanwhile keep theirs."""
    results = json.loads(out.read_text()) if out.exists() else {}
    results.setdefault(variant, []).append(row)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(out)


def link_training_scenes(run: Path, root: Path, folder: Path) -> Path:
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
