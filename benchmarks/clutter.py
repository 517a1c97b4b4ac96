"""Clutter: a grasp for every object on the table, all at once and one by one, on real objects.

Composites (:mod:`models.composite`) of N real Cornell objects, each lifted from its own scene
and laid at a free spot of another scene's table (that scene's own object covered by the empty
table), labels moved with them. Every frame goes through the service's own detection
(:func:`service.detector.run_detection`, the served view and ranking) without an ``roi``.
Object-wise: a model is scored only on composites of objects it never trained on (the test
scenes of its training summary, else its validation carve-out), so a cross-validation model
meets only its own test fold's objects.

Scores per N:
- **coverage**: objects with a correct grasp (rectangle metric, against that object's labels)
  among the ``top_k = N`` grasps of one answer;
- **precision**: the share of those N grasps that are correct for some object;
- **one by one**: take the top grasp, take that object away (the composite rebuilt without it),
  ask again; objects cleared before the first miss.

The honesty check: each unseen object moved to another table alone (N = 1) must score like its
own scene, or the compositing (not the clutter) is what is measured.

    python -m benchmarks.clutter \\
        --model models/weights/rescnn-cornell.onnx=benchmarks/results/summary_1.2.0_seed1.json \\
        --n 2 3 5 --composites 30 --json benchmarks/results/clutter.json --png benchmarks/results/clutter.jpg
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from benchmarks.robot import Detect, attempt, service_detector
from benchmarks.stats import command_line
from models.composite import Composite, Cutout, clear_table, compose, cut_out, empty_table
from models.datasets import DEFAULT_CORNELL_ROOT, Scene, load_dataset
from models.drawing import PREDICTED, TRUTH, draw_grasps
from models.geometry import Grasp, grasp_matches
from models.views import VIEW_NAMES

__all__ = [
    "ObjectPool",
    "all_at_once",
    "compose_frames",
    "load_pool",
    "make_composites",
    "one_by_one",
    "scenes_unseen_by",
]


@dataclass
class ObjectPool:
    """The shared scenes, their objects cut out, and the empty table they are laid on."""

    scenes: list[Scene]
    cutouts: list[Cutout]
    plate: tuple[np.ndarray, np.ndarray]

    def base(self, k: int) -> Scene:
        return clear_table(self.scenes[k], self.cutouts[k], self.plate)


def load_pool(root: Path) -> ObjectPool:
    scenes = load_dataset(root, "cornell")
    cutouts = [cut_out(s) for s in tqdm(scenes, desc="cut out", unit="scene", leave=False)]
    return ObjectPool(scenes, cutouts, empty_table(scenes, cutouts))


def scenes_unseen_by(summary: Path, table: ObjectPool) -> list[str]:
    """The scenes a run never trained on: its test fold, else its validation carve-out.

    ``all`` instead of a summary takes every scene: objects the model may have trained on, which
    measures the service's handling of several objects rather than generalisation.
    """
    if str(summary) == "all":
        return [s.name for s in table.scenes]
    s = json.loads(Path(summary).read_text())
    names = s.get("test_scenes") or s.get("val_scenes")
    if not names:
        raise ValueError(f"{summary} names no test or validation scenes: nothing unseen to compose")
    return list(names)


def all_at_once(detect: Detect, comp: Composite) -> tuple[int, int, list[Grasp]]:
    """(objects covered, grasps correct, the grasps) for one answer of ``top_k`` = the object count."""
    grasps = detect(comp.rgb, comp.depth, len(comp.objects))
    covered = sum(any(grasp_matches(g, o.grasps) for g in grasps) for o in comp.objects)
    correct = sum(any(grasp_matches(g, o.grasps) for o in comp.objects) for g in grasps)
    return covered, correct, grasps


def one_by_one(
    detect: Detect, base: Scene, comp: Composite, cutouts: Sequence[Cutout], tries: int = 1, policy: str = "exclude"
) -> int:
    """Objects cleared before the robot gives up: each success takes its object away (the composite
    rebuilt without it), and the robot gives up after ``tries`` misses in a row, trying again as
    ``policy`` says (:func:`benchmarks.robot.attempt`). One try is giving up at the first miss."""
    left = list(range(len(cutouts)))
    current: Composite | None = comp
    cleared = 0
    while left and current is not None:
        objects = current.objects
        made = attempt(
            detect,
            current.rgb,
            current.depth,
            lambda g, objects=objects: any(grasp_matches(g, o.grasps) for o in objects),
            tries,
            policy,
        )
        if not made or not made[-1].success:
            break
        hit = [i for i, o in zip(left, objects, strict=True) if grasp_matches(made[-1].grasp, o.grasps)]
        cleared += 1
        left.remove(hit[0])
        spots = [comp.objects[i].at for i in left]
        current = compose(base, [cutouts[i] for i in left], np.random.default_rng(0), at=spots) if left else None
    return cleared


def _draw(comp: Composite, grasps: Sequence[Grasp]) -> np.ndarray:
    img = comp.rgb
    for o in comp.objects:
        img = draw_grasps(img, o.grasps, TRUTH, 1)
    img = draw_grasps(img, grasps, PREDICTED, 3)
    for rank, g in enumerate(grasps, 1):
        x, y = (int(v) for v in g.center)
        cv2.putText(img, str(rank), (x + 6, y - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.8, PREDICTED, 2, cv2.LINE_AA)
    return img


def _sheet(pictures: Sequence[np.ndarray], columns: int = 3, width: int = 480) -> np.ndarray:
    """Frames side by side at one width, their aspect kept (a short last row padded black)."""
    h, w = pictures[0].shape[:2]
    size = (width, round(h * width / w))
    tiles = [cv2.resize(p, size, interpolation=cv2.INTER_AREA) for p in pictures]
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    return np.vstack([np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)])


def _pick(pool: Sequence[int], table: ObjectPool, n: int, rng: np.random.Generator) -> list[int]:
    """N scenes of distinct objects where the pool has them; objects repeat (other scenes) where not."""
    by_object: dict[str | None, list[int]] = {}
    for k in pool:
        by_object.setdefault(table.scenes[k].object_id, []).append(k)
    objects = list(by_object)
    order = list(rng.permutation(len(objects)))
    while len(order) < n:
        order += list(rng.permutation(len(objects)))
    chosen: list[int] = []
    for o in order[:n]:
        options = [k for k in by_object[objects[o]] if k not in chosen] or by_object[objects[o]]
        chosen.append(int(rng.choice(options)))
    return chosen


def make_composites(
    table: ObjectPool, pool: Sequence[int], n: int, count: int, rng: np.random.Generator
) -> Iterator[tuple[Scene, list[int], Composite]]:
    """``count`` composites of ``n`` objects of the ``pool`` scenes, each on a random other table."""
    for _ in range(count):
        comp = None
        while comp is None:
            base = table.base(int(rng.integers(len(table.scenes))))
            picked = _pick(pool, table, n, rng)
            comp = compose(base, [table.cutouts[k] for k in picked], rng)
        yield base, picked, comp


def compose_frames(table: ObjectPool, n: int, count: int, seed: int = 0) -> list[Composite]:
    """``count`` composites of ``n`` of any of the shared objects (for timing: which objects does not matter)."""
    rng = np.random.default_rng(seed)
    return [comp for _, _, comp in make_composites(table, range(len(table.scenes)), n, count, rng)]


def _other_table(table: ObjectPool, k: int, rng: np.random.Generator) -> int:
    """A base scene whose own object is another one than scene ``k``'s."""
    others = [b for b, s in enumerate(table.scenes) if s.object_id != table.scenes[k].object_id]
    return int(rng.choice(others))


def run_model(
    detect: Detect, table: ObjectPool, unseen: Sequence[str], ns: Sequence[int], composites: int, seed: int
) -> dict:
    """Every score for one model on composites of ``unseen`` scenes' objects."""
    pool = [k for k, s in enumerate(table.scenes) if s.name in set(unseen)]
    if not pool:
        raise ValueError(f"none of the unseen scenes {list(unseen)[:3]}... is among the loaded scenes")
    rng = np.random.default_rng(seed)
    report: dict = {"objects": sorted({str(table.scenes[k].object_id) for k in pool}), "n": {}}
    pictures = []
    honest = {"own_scene": 0, "same_spot": 0, "free_spot": 0, "scenes": len(pool)}
    for k in pool:
        s, cutout = table.scenes[k], table.cutouts[k]
        honest["own_scene"] += bool(grasp_matches(detect(s.rgb, s.depth, 1)[0], s.grasps))
        base = table.base(_other_table(table, k, rng))
        for key, at in (("same_spot", [cutout.origin]), ("free_spot", None)):
            moved = compose(base, [cutout], rng, at=at)
            g = detect(moved.rgb, moved.depth, 1) if moved is not None else []
            honest[key] += bool(g and grasp_matches(g[0], moved.objects[0].grasps))
    report["single"] = honest
    for n in ns:
        covered = correct = cleared = made = 0
        ms = []
        for base, picked, comp in tqdm(
            make_composites(table, pool, n, composites, rng),
            total=composites,
            desc=f"N={n}",
            unit="composite",
            leave=False,
        ):
            t0 = time.perf_counter()
            c, r, grasps = all_at_once(detect, comp)
            ms.append((time.perf_counter() - t0) * 1e3)
            covered, correct, made = covered + c, correct + r, made + 1
            cleared += one_by_one(detect, base, comp, [table.cutouts[k] for k in picked])
            if made == 1:  # the first composite of each N is drawn
                pictures.append(_draw(comp, grasps))
        total = n * made
        report["n"][str(n)] = {
            "composites": made,
            "objects": total,
            "coverage": covered,
            "precision": correct,
            "one_by_one": cleared,
            "detect_ms_p50": float(np.median(ms)),
        }
    return report | {"pictures": pictures}


def pooled(reports: Sequence[dict]) -> dict:
    """The models' scores summed per N (each model on its own unseen objects)."""
    out: dict = {"single": {}, "n": {}}
    for key in ("own_scene", "same_spot", "free_spot", "scenes"):
        out["single"][key] = sum(r["single"][key] for r in reports)
    for n in reports[0]["n"]:
        out["n"][n] = {
            k: sum(r["n"][n][k] for r in reports)
            for k in ("composites", "objects", "coverage", "precision", "one_by_one")
        }
    return out


def _pair(text: str) -> tuple[Path, Path]:
    model, _, summary = text.partition("=")
    if not summary:
        raise argparse.ArgumentTypeError(f"expected MODEL=SUMMARY, got {text!r}")
    return Path(model), Path(summary)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.clutter", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model",
        type=_pair,
        action="append",
        required=True,
        help="MODEL=SUMMARY: a .onnx or .pt and the training summary naming its unseen scenes (repeatable)",
    )
    parser.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    parser.add_argument("--n", type=int, nargs="+", default=[2, 3, 5], help="objects per composite")
    parser.add_argument("--composites", type=int, default=30, help="composites per N and model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--view", default="clutter", choices=VIEW_NAMES, help="the service's GRASP_VIEW to measure")
    parser.add_argument(
        "--ranking",
        default="objects",
        choices=["objects", "quality"],
        help="objects: grasps dealt over the objects found (served); quality: by quality alone (1.3.0's)",
    )
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path, help="composites with their labels (green) and the answer (red, ranked)")
    args = parser.parse_args(argv)
    table = load_pool(args.data)
    reports, pictures = [], []
    for model, summary in args.model:
        detect, engine = service_detector(model, args.view, spread=args.ranking == "objects")
        r = run_model(detect, table, scenes_unseen_by(summary, table), args.n, args.composites, args.seed)
        pictures += r.pop("pictures")
        reports.append({"model": str(model), "summary": str(summary), "version": engine.info.version} | r)
        print(json.dumps({"model": str(model), "single": r["single"], "n": r["n"]}))
    report = {
        "view": args.view,
        "ranking": args.ranking,
        "seed": args.seed,
        "models": reports,
        "pooled": pooled(reports),
    }
    for n, r in report["pooled"]["n"].items():
        print(
            f"N={n}: coverage {r['coverage']}/{r['objects']}, precision {r['precision']}/{r['objects']}, "
            f"one by one {r['one_by_one']}/{r['objects']}"
        )
    s = report["pooled"]["single"]
    print(
        f"one object: own scene {s['own_scene']}/{s['scenes']}; on another table at its own spot "
        f"{s['same_spot']}/{s['scenes']}, at a free spot {s['free_spot']}/{s['scenes']}"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        command = command_line("benchmarks.clutter", argv)
        args.json.write_text(json.dumps(report | {"command": command}, indent=2) + "\n")
    if args.png and pictures:
        cv2.imwrite(str(args.png), cv2.cvtColor(_sheet(pictures), cv2.COLOR_RGB2BGR))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
