"""`grasp evaluate`: rectangle-metric accuracy of a checkpoint or an ONNX file on real scenes, viewed as served."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from models.datasets import DEFAULT_CORNELL_ROOT
from models.geometry import DecodeParams
from models.shipped import SHIPPED_ONNX
from models.splits import SplitKind
from models.training.config import TrainConfig
from models.views import VIEW_NAMES, ObjectView, View, view_named

__all__ = ["add_parser", "predictor", "run"]


def predictor(model: Path, provider: str | None):
    """An ONNX file through onnxruntime (as served), a checkpoint through torch."""
    if model.suffix == ".onnx":
        from service.engine import OnnxEngine

        return OnnxEngine.from_path(model, providers=[provider] if provider else None)
    from models.checkpoint import TorchPredictor

    return TorchPredictor.from_checkpoint(model)


def _run_parts(run: Path | None) -> dict[str, set[str]]:
    """The scene names a training run used for each part, from its ``summary.json``."""
    if run is None:
        return {}
    path = run / "summary.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: --run needs a finished training run")
    summary = json.loads(path.read_text())
    parts = {"train": "train_scenes", "validation": "val_scenes", "test": "test_scenes", "crops": "val_crop_scenes"}
    return {part: set(summary.get(key, [])) for part, key in parts.items()}


def _view(args: argparse.Namespace, model) -> View:
    return view_named(args.view, args.view_zoom, getattr(model, "any_size", True))


def _result(args: argparse.Namespace, model, parts: dict[str, set[str]]):
    """Crops: only the run's held-out crop scenes when ``--run`` is given (never crops it trained on)."""
    from models.evaluation import evaluate, evaluate_crops

    params = DecodeParams(angle_agreement=args.angle_agreement)
    if args.format == "cornell-crops":
        from models.crops import load_cornell_crops

        crops, _ = load_cornell_crops(args.data, scenes=parts.get("crops"), limit=args.limit)
        return evaluate_crops(model, crops, params=params), None
    from models.datasets import load_dataset
    from models.splits import k_fold

    scenes = load_dataset(args.data, args.format, args.limit)
    if args.fold is not None:
        scenes = [scenes[i] for i in k_fold(scenes, args.split, args.folds, args.seed)[args.fold].test]
    return evaluate(model, scenes, progress=True, params=params, view=_view(args, model)), scenes


def _report(args: argparse.Namespace, result, parts: dict[str, set[str]]) -> dict[str, dict[str, int]]:
    """Print the score (and per part of ``--run``); the parts' counts, for the JSON file."""
    print(
        f"{args.model.name} on {args.data} ({args.format}): {result.correct}/{result.n} = "
        f"{100 * result.accuracy:.1f} % (rectangle metric: angle < 30 deg, IoU > 0.25)"
    )
    by_part = {}
    for part, names in parts.items():
        hits = [r.correct for r in result.scenes if r.name in names]
        if hits and part != "crops":
            by_part[part] = {"n": len(hits), "correct": int(sum(hits))}
            print(f"  {part} scenes of {args.run}: {sum(hits)}/{len(hits)}")
    if result.summary()["failed"]:
        print("failed:", " ".join(result.summary()["failed"]))
    return by_part


def run(args: argparse.Namespace) -> int:
    from models.evaluation import EvalResult, write_grid

    parts = _run_parts(args.run)
    model = predictor(args.model, args.provider)
    result, scenes = _result(args, model, parts)
    by_part = _report(args, result, parts)
    if args.json:
        result.write_json(
            args.json,
            command=" ".join(["grasp", *args.argv]),
            model=str(args.model),
            data=str(args.data),
            format=args.format,
            parts=by_part,
        )
    if args.grid and scenes is not None:
        if args.grid_failures:
            result = EvalResult(tuple(r for r in result.scenes if not r.correct) or result.scenes)
        write_grid(result, scenes, args.grid)
        print(f"picture grid: {args.grid}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("evaluate", help="rectangle-metric accuracy of a checkpoint or ONNX file")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--model", type=Path, default=SHIPPED_ONNX, help=".pt checkpoint or .onnx file")
    p.add_argument("--format", default="cornell", choices=["cornell", "jacquard", "jacquard-stereo", "cornell-crops"])
    p.add_argument("--run", type=Path, help="a training run: split the score into its train/validation scenes")
    p.add_argument(
        "--angle-agreement",
        type=float,
        default=DecodeParams.angle_agreement,
        metavar="K",
        help="weigh quality by the angles' agreement to the power K (1: as 1.2.0 was first decoded; default: off)",
    )
    p.add_argument(
        "--view",
        choices=VIEW_NAMES,
        default="clutter",
        help="clutter: as served (the object view, or the whole table when things lie apart; default); object: "
        "the square around what stands on the support; table: the whole frame at that scale; frame: the centred square",
    )
    p.add_argument("--view-zoom", type=float, default=ObjectView.zoom, help="the object and table views' zoom")
    p.add_argument("--json", type=Path, help="write the result as JSON here")
    p.add_argument("--grid", type=Path, help="write a PNG grid of predicted (red) vs true (green) grasps")
    p.add_argument("--grid-failures", action="store_true", help="draw only the scenes the model got wrong")
    p.add_argument("--split", choices=SplitKind.__args__, default=TrainConfig.split)
    p.add_argument("--folds", type=int, default=TrainConfig.folds)
    p.add_argument("--fold", type=int, help="evaluate only this fold's test scenes")
    p.add_argument("--seed", type=int, default=TrainConfig.seed)
    p.add_argument("--limit", type=int)
    p.add_argument("--provider", help="onnxruntime execution provider for .onnx models")
    return p
