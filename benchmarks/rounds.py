"""Learning from outcomes over rounds: a robot's tries become the dataset the next model is fine-tuned on.

Objects the base never saw (its run's unseen Cornell objects and the Jacquard objects), their scenes
sorted by name. Round r: the simulated robot (:func:`benchmarks.teach.outcomes`: up to 5 tries,
each the served answer's first grasp with the earlier misses excluded, judged by the rectangle
metric) tries scene r of every object with the current model; the outcomes go into one dataset
through the service's own store (a success as a positive, misses as negatives); ``grasp
finetune``'s defaults fine-tune the base on the whole dataset, and that is the next round's model.
Scored after every round, first try: the objects' scenes no round will try (held out), and the
base's training scenes (forgetting). Round 0 is the base.

Round models and the dataset are kept under ``--work``, rows in ``--json`` as they finish, so a cut
run continues from its last finished round:

    python -m benchmarks.rounds --run runs/shipped-1.3 --rounds 2 --work runs/rounds \\
        --json benchmarks/results/rounds.json --png benchmarks/results/rounds.png
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from benchmarks.robot import service_detector
from benchmarks.stats import command_line
from benchmarks.teach import as_labels, link_training_scenes, outcomes, store_labels, unseen_objects
from models.checkpoint import TorchPredictor
from models.datasets import (
    DEFAULT_CORNELL_ROOT,
    DEFAULT_JACQUARD_ROOT,
    Scene,
    load_cornell,
    load_jacquard,
)
from models.evaluation import evaluate
from models.finetune import FinetuneConfig, add_recipe_flags, finetune, recipe_options
from service.dataset import SceneStore

__all__ = ["schedule"]


def schedule(by_object: dict[str, list[str]], rounds: int) -> tuple[list[list[str]], list[str]]:
    """Scene r (by name) of every object for round r, and the objects' scenes no round tries.

    Only objects with more scenes than rounds take part, so every one of them is held out somewhere.
    """
    kept = [sorted(names) for _, names in sorted(by_object.items()) if len(names) > rounds]
    return [[names[r] for names in kept] for r in range(rounds)], [n for names in kept for n in names[rounds:]]


def _score(model: Path, held: Sequence[Scene], trained: Sequence[Scene]) -> dict:
    predictor = TorchPredictor.from_checkpoint(model)
    return {
        "held_out": {"n": len(held), "correct": evaluate(predictor, held).correct},
        "trained_on": {"n": len(trained), "correct": evaluate(predictor, trained).correct},
    }


def _drop_unfinished(dataset: Path, rows: Sequence[dict]) -> None:
    """Scenes a cut round stored before its fine-tune finished: gone, so the round stores them once.

    The finished rounds stored one scene per tried scene with an outcome, in order (SceneStore names)."""
    kept = sum(1 for row in rows if row["round"] for made in row["tried"].values() if made)
    if dataset.is_dir():
        store = SceneStore(dataset, max_scenes=9999)
        for scene in store.scenes()[kept:]:
            store.delete(scene.scene)


def _plot(rows: Sequence[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (acc, data) = plt.subplots(1, 2, figsize=(9, 3.6))
    r = [row["round"] for row in rows]
    for part, label in (("held_out", "held-out scenes of the objects"), ("trained_on", "base's training scenes")):
        acc.plot(r, [100 * row[part]["correct"] / row[part]["n"] for row in rows], marker="o", label=label)
    acc.set(xlabel="round", ylabel="first-try success, %", xticks=r, title="after each round's fine-tune")
    acc.set_ylim(0, 102)
    acc.legend(fontsize=8)
    tried = [row for row in rows if row["round"]]
    x = [row["round"] for row in tried]
    data.bar(x, [row["successes"] for row in tried], label="successes (positives)")
    data.bar(
        x, [row["misses"] for row in tried], bottom=[row["successes"] for row in tried], label="misses (negatives)"
    )
    data.set(xlabel="round", ylabel="tries", xticks=x, title="outcomes collected in the round")
    data.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.rounds", description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, required=True, help="the base run: final.pt and summary.json")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--work", type=Path, required=True, help="the dataset and each round's model (kept, to continue)")
    p.add_argument("--view", default="clutter")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--png", type=Path)
    add_recipe_flags(p)  # grasp finetune's defaults unless told
    args = p.parse_args(argv)
    recipe = recipe_options(args)
    summary = json.loads((args.run / "summary.json").read_text())
    jacquard = load_jacquard(args.jacquard)[0]
    by_name = {s.name: s for s in [*load_cornell(args.data)[0], *jacquard]}
    unseen = unseen_objects(summary, jacquard)
    names, held_names = schedule(unseen["cornell"] | unseen["jacquard"], args.rounds)
    tries = [[by_name[n] for n in r] for r in names]
    held = [by_name[n] for n in held_names]
    trained = [by_name[n] for n in summary["train_scenes"]]
    report = json.loads(args.json.read_text()) if args.json.exists() else {}
    report |= {"command": command_line("benchmarks.rounds", argv), "recipe": recipe, "held_out": [s.name for s in held]}
    rows = report.setdefault("rounds", [])
    if not rows:
        rows.append({"round": 0, "model": str(args.run / "final.pt")} | _score(args.run / "final.pt", held, trained))
    dataset = args.work / "dataset"
    _drop_unfinished(dataset, rows)
    for r in range(len(rows), args.rounds + 1):
        current = Path(rows[-1]["model"])
        made = outcomes(service_detector(current, args.view)[0], tries[r - 1])
        store_labels(tries[r - 1], as_labels(made), dataset)
        out = args.work / f"round{r}"
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as replay:
            linked = None if args.no_replay else link_training_scenes(args.run, args.data, Path(replay))
            finetune(FinetuneConfig(data=dataset, out=out, base=args.run / "final.pt", replay=linked, **recipe))
        row = {"round": r, "model": str(out / "model.pt"), "seconds": round(time.perf_counter() - t0, 1)}
        row |= {"tried": {s.name: [t.success for t in m] for s, m in zip(tries[r - 1], made, strict=True)}}
        row |= {
            "successes": sum(t.success for m in made for t in m),
            "misses": sum(not t.success for m in made for t in m),
        }
        rows.append(row | _score(out / "model.pt", held, trained))
        print(json.dumps(rows[-1]), flush=True)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    args.json.write_text(json.dumps(report, indent=1) + "\n")
    for row in rows:
        h, t = row["held_out"], row["trained_on"]
        print(f"round {row['round']}: held-out {h['correct']}/{h['n']}, trained-on {t['correct']}/{t['n']}")
    if args.png:
        _plot(rows, args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
