"""Tries to success: a robot that may try again after a miss, on single scenes and on clutter cleared one by one.

Every try goes through the service's own detection (:func:`benchmarks.robot.service_detector`) and
is judged by the rectangle metric; a robot tries again as one of three policies says
(:mod:`benchmarks.robot`): ``exclude`` the earlier misses on a re-imaged frame, the first answer's
own ``order`` (``top_k`` = tries, asked once), or ``repeat`` (no memory: the same first grasp).

- **singles**: every shared Cornell scene the model never trained on (its run's test or validation
  scenes) and every Jacquard scene; then all Cornell scenes as a robot would meet them, each
  marked trained-on or not: the try on which each was grasped.
- **clutter**: composites of ``--n`` of the unseen objects (:mod:`benchmarks.clutter`), cleared one
  object at a time with up to ``--tries`` tries per object (``exclude``, ``order``) against giving
  up at the first miss: objects cleared per table.

    python -m benchmarks.retry --model models/weights/rescnn-cornell.onnx \\
        --summary benchmarks/results/summary_1.2.0_seed1.json \\
        --json benchmarks/results/retry.json --png benchmarks/results/retry.png
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks.clutter import ObjectPool, load_pool, make_composites, one_by_one
from benchmarks.robot import POLICIES, Detect, attempt, service_detector, tries_to_success
from benchmarks.stats import command_line
from models.datasets import DEFAULT_CORNELL_ROOT, DEFAULT_JACQUARD_ROOT, Scene, load_jacquard
from models.geometry import grasp_matches
from models.views import VIEW_NAMES

__all__ = ["clutter_clearing", "cumulative", "single_scenes"]

GIVE_UP = "first miss"  # the clutter robot that stops at its first miss


def single_scenes(detect: Detect, scenes: Sequence[Scene], tries: int) -> dict[str, dict[str, int | None]]:
    """policy -> scene -> the try that grasped it (None: every try missed)."""
    return {
        policy: {
            s.name: tries_to_success(
                attempt(detect, s.rgb, s.depth, lambda g, s=s: grasp_matches(g, s.grasps), tries, policy)
            )
            for s in tqdm(scenes, desc=policy, unit="scene", leave=False)
        }
        for policy in POLICIES
    }


def cumulative(by_scene: dict[str, int | None], tries: int) -> list[int]:
    """Scenes grasped within 1, 2, ... ``tries`` tries."""
    return [sum(1 for t in by_scene.values() if t is not None and t <= k) for k in range(1, tries + 1)]


def clutter_clearing(
    detect: Detect, pool: ObjectPool, unseen: set[str], n: int, tables: int, tries: int, seed: int
) -> dict[str, list[int]]:
    """policy -> objects cleared on each table (the same tables for every policy)."""
    chosen = [k for k, s in enumerate(pool.scenes) if s.name in unseen]
    made = list(make_composites(pool, chosen, n, tables, np.random.default_rng(seed)))
    plans = {"exclude": (tries, "exclude"), "order": (tries, "order"), GIVE_UP: (1, "exclude")}
    return {
        name: [
            one_by_one(detect, base, comp, [pool.cutouts[k] for k in picked], t, policy)
            for base, picked, comp in tqdm(made, desc=name, unit="table", leave=False)
        ]
        for name, (t, policy) in plans.items()
    }


def _plot(report: dict, path: Path) -> None:
    """Cumulative success per try for each set of singles and policy, and objects cleared per table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    sets = report["singles"]
    fig, axes = plt.subplots(1, len(sets) + 1, figsize=(4.2 * (len(sets) + 1), 3.8))
    tries = report["tries"]
    width = 0.8 / len(POLICIES)
    for ax, (name, part) in zip(axes, sets.items(), strict=False):
        for i, policy in enumerate(POLICIES):
            left = [part["n"] - k for k in part[policy]["within"]]
            x = np.arange(1, tries + 1) + (i - 1) * width
            ax.bar(x, left, width, label=policy)
            for xi, v in zip(x, left, strict=True):
                ax.annotate(str(v), (xi, v), ha="center", va="bottom", fontsize=7)
        ax.set(
            title=f"{name} ({part['n']} scenes)", xlabel="tries", ylabel="not grasped yet", xticks=range(1, tries + 1)
        )
        ax.set_ylim(0, max(2, max(part["n"] - part[p]["within"][0] for p in POLICIES) + 1))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8)
    ax = axes[-1]
    c = report["clutter"]
    width = 0.8 / len(c["cleared"])
    for i, (policy, per_table) in enumerate(c["cleared"].items()):
        counts = np.bincount(per_table, minlength=c["n"] + 1)
        ax.bar(np.arange(c["n"] + 1) + (i - 1) * width, counts, width, label=f"{policy}: {sum(per_table)}")
    ax.set(title=f"clutter, {c['tables']} tables of {c['n']} unseen objects", xlabel="objects cleared", ylabel="tables")
    ax.legend(fontsize=8, title=f"up to {tries} tries per object", title_fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _summary(by_policy: dict[str, dict[str, int | None]], tries: int, trained: set[str] | None = None) -> dict:
    part: dict = {"n": len(next(iter(by_policy.values())))}
    for policy, by_scene in by_policy.items():
        part[policy] = {"within": cumulative(by_scene, tries), "scenes": by_scene}
    if trained is not None:
        part["trained_on"] = sorted(trained)
        for policy, by_scene in by_policy.items():
            seen = {k: v for k, v in by_scene.items() if k in trained}
            rest = {k: v for k, v in by_scene.items() if k not in trained}
            part[policy] |= {"within_trained_on": cumulative(seen, tries), "within_unseen": cumulative(rest, tries)}
    return part


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.retry", description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True, help="a .onnx or .pt (served as ONNX)")
    p.add_argument("--summary", type=Path, required=True, help="its training summary (train, test or val scenes)")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT)
    p.add_argument("--tries", type=int, default=3)
    p.add_argument("--n", type=int, default=3, help="objects per clutter table")
    p.add_argument("--tables", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--view", default="clutter", choices=VIEW_NAMES)
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--png", type=Path)
    args = p.parse_args(argv)
    detect, engine = service_detector(args.model, args.view)
    summary = json.loads(args.summary.read_text())
    pool = load_pool(args.data)
    unseen = set(summary.get("test_scenes") or summary["val_scenes"])
    trained = set(summary["train_scenes"])
    jacquard = load_jacquard(args.jacquard)[0]
    cornell = single_scenes(detect, pool.scenes, args.tries)
    singles = {
        "Cornell, never trained on": _summary(
            {policy: {k: v for k, v in by.items() if k in unseen} for policy, by in cornell.items()}, args.tries
        ),
        "Jacquard": _summary(single_scenes(detect, jacquard, args.tries), args.tries),
        "all 81 Cornell": _summary(cornell, args.tries, trained),
    }
    cleared = clutter_clearing(detect, pool, unseen, args.n, args.tables, args.tries, args.seed)
    report = {
        "command": command_line("benchmarks.retry", argv),
        "model": str(args.model),
        "version": engine.info.version,
        "view": args.view,
        "tries": args.tries,
        "singles": singles,
        "clutter": {"n": args.n, "tables": args.tables, "seed": args.seed, "cleared": cleared},
    }
    for name, part in singles.items():
        print(name, part["n"], {policy: part[policy]["within"] for policy in POLICIES})
    print("clutter cleared", {k: f"{sum(v)}/{args.n * args.tables}" for k, v in cleared.items()})
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1) + "\n")
    if args.png:
        _plot(report, args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
