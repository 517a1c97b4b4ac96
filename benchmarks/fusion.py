"""Two networks, one answer: an RGB-D Res-CNN's maps joined with an RGB-only Res-CNN's (issue 22, item 3).

Why: an RGB-only Res-CNN trained on the 5,005 colour crops of ~210 other Cornell objects scored, judged
from outside on unseen objects, about like the RGB-D model, and the pixel-wise larger of the two
qualities did better on Jacquard. Whether joining them pays is measured here only on scenes *neither*
network trained on: the RGB-D run's scenes outside its ``train_scenes`` (its test fold, or the shipped
run's carve-out) and every Jacquard scene (perfect and stereo depth). Both networks see the same view
of each frame, chosen from its depth as served; the RGB network gets the colour planes of that input.

Rules (per pixel): ``rgbd`` and ``rgb`` each network alone; ``mean`` every map averaged (the angle as
the mean of the (cos 2θ, sin 2θ) vectors); ``max`` the larger quality, with the angle and width of the
network that gave it. The same decoder then picks the grasps. ``--cost`` times the two ONNX files as
served (onnxruntime, the table view's input, calls taken in turn) against the RGB-D file alone.

    python -m benchmarks.fusion --rgb runs/pre-rgb-crops/final.pt \\
        --rgbd runs/shipped-1.3/final.pt=runs/shipped-1.3 --cost models/weights/rescnn-cornell.onnx rgb.onnx \\
        --json benchmarks/results/fusion.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.stats import command_line
from models.checkpoint import TorchPredictor
from models.datasets import DEFAULT_CORNELL_ROOT, DEFAULT_JACQUARD_ROOT, Scene, load_dataset
from models.evaluation import evaluate
from models.modelinfo import ModelInfo
from models.pipeline import Maps, Predictor

RULES = ("rgbd", "rgb", "mean", "max")


def fuse(a: Maps, b: Maps, rule: str) -> Maps:
    """Join two networks' (quality, cos 2θ, sin 2θ, width) maps by ``rule`` (see the module's text)."""
    if rule == "rgbd":
        return a
    if rule == "rgb":
        return b
    if rule == "mean":
        return tuple((x + y) / 2 for x, y in zip(a, b, strict=True))  # type: ignore[return-value]
    if rule == "max":
        first = a[0] >= b[0]
        return tuple(np.where(first, x, y) for x, y in zip(a, b, strict=True))  # type: ignore[return-value]
    raise ValueError(f"unknown fusion rule {rule!r}; one of {RULES}")


class FusedPredictor:
    """The RGB-D network's input goes to both; the RGB network reads its colour planes (the first three)."""

    def __init__(self, rgbd: Predictor, rgb: Predictor, rule: str) -> None:
        if rgbd.info.spec.channels != ("r", "g", "b", "depth") or rgb.info.spec.channels != ("r", "g", "b"):
            raise ValueError(
                f"need an RGB-D and an RGB network, got {rgbd.info.spec.channels} and {rgb.info.spec.channels}"
            )
        if rgbd.info.spec.width_scale != rgb.info.spec.width_scale:
            raise ValueError("the two networks decode width differently: their maps cannot be joined")
        self.rgbd, self.rgb, self.rule = rgbd, rgb, rule
        self.info: ModelInfo = rgbd.info
        self.any_size = True

    def predict(self, batch: np.ndarray) -> Maps:
        a = self.rgbd.predict(batch) if self.rule != "rgb" else None
        b = self.rgb.predict(batch[:, :3]) if self.rule != "rgbd" else None
        return fuse(a, b, self.rule)  # type: ignore[arg-type]


def unseen_cornell(run: Path, scenes: list[Scene]) -> list[Scene]:
    """The Cornell scenes the RGB-D run did not train on (from its ``summary.json``)."""
    trained = set(json.loads((run / "summary.json").read_text())["train_scenes"])
    return [s for s in scenes if s.name not in trained]


def cost(rgbd_onnx: Path, rgb_onnx: Path, repeats: int) -> dict:
    """What the second network costs as served: onnxruntime, the table view's 272 x 360 input."""
    from service.engine import OnnxEngine
    from service.speed import interleaved_ms

    rgbd, rgb = OnnxEngine.from_path(rgbd_onnx), OnnxEngine.from_path(rgb_onnx)
    batch = np.random.default_rng(0).standard_normal((1, 4, 272, 360)).astype(np.float32)
    runners = {
        "rgbd": lambda: rgbd.predict(batch),
        "rgbd+rgb, max": lambda: fuse(rgbd.predict(batch), rgb.predict(batch[:, :3]), "max"),
    }
    ms = {name: float(np.median(t)) for name, t in interleaved_ms(runners, repeats).items()}
    return {"onnx": [str(rgbd_onnx), str(rgb_onnx)], "ms_272x360": ms, "ratio": ms["rgbd+rgb, max"] / ms["rgbd"]}


def run(args: argparse.Namespace) -> dict:
    rgb = TorchPredictor.from_checkpoint(args.rgb)
    cornell = load_dataset(args.cornell, "cornell") if args.rgbd else []
    jacquard = {fmt: load_dataset(args.jacquard, fmt) for fmt in ("jacquard", "jacquard-stereo")} if args.rgbd else {}
    rows = []
    for pair in args.rgbd:
        model, run_dir = pair.split("=", 1)
        rgbd = TorchPredictor.from_checkpoint(Path(model))
        sets = {"cornell unseen": unseen_cornell(Path(run_dir), cornell), **jacquard}
        row: dict = {"rgbd": model, "run": run_dir, "sets": {}}
        for name, scenes in sets.items():
            row["sets"][name] = {}
            for rule in RULES:
                result = evaluate(FusedPredictor(rgbd, rgb, rule), scenes)
                row["sets"][name][rule] = {
                    "n": result.n,
                    "correct": result.correct,
                    "failed": result.summary()["failed"],
                }
            print(name, model, {r: f"{v['correct']}/{v['n']}" for r, v in row["sets"][name].items()}, flush=True)
        rows.append(row)
    scores = {
        "rows": rows,
        "totals": {rule: sum(s[rule]["correct"] for r in rows for s in r["sets"].values()) for rule in RULES},
        "n": sum(s["rgbd"]["n"] for r in rows for s in r["sets"].values()),
    }
    return {
        "command": args.command,
        "rgb": str(args.rgb),
        **(scores if rows else {}),
        **({"cost": cost(*args.cost, args.repeats)} if args.cost else {}),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rgb", type=Path, required=True, help="the RGB-only checkpoint (trained on no RGB-D scene)")
    p.add_argument("--rgbd", nargs="*", default=[], help="CHECKPOINT=RUN_DIR: an RGB-D checkpoint and its run")
    p.add_argument("--cost", nargs=2, type=Path, metavar=("RGBD_ONNX", "RGB_ONNX"), help="time both as served")
    p.add_argument("--cornell", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT)
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    args.command = command_line("benchmarks.fusion", argv)
    report = run(args)
    print(json.dumps({k: v for k, v in report.items() if k in ("totals", "n", "cost")}, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
