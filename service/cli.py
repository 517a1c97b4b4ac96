"""The `grasp` command: train, crossval, evaluate, export, serve.

Each subcommand imports its own module when it runs, so `grasp serve` on the robot never loads
torch and `grasp --help` starts instantly.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from models.datasets import DEFAULT_CORNELL_ROOT
from models.geometry import DecodeParams
from models.views import VIEW_NAMES, ObjectView, View, view_named

__all__ = ["main"]

DEFAULT_ONNX = Path(__file__).resolve().parent.parent / "models" / "weights" / "rescnn-cornell.onnx"


def _add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT, help="dataset root (default: %(default)s)")
    p.add_argument("--format", default="cornell", choices=["cornell", "jacquard", "jacquard-stereo"])
    p.add_argument("--out", type=Path, required=True, help="run directory for checkpoints and summaries")
    p.add_argument("--steps", type=int, default=5000, help="optimiser steps in all (default: %(default)s)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", choices=["image", "object"], default="object")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--val-fraction", type=float, default=0.15, help="validation share of the training scenes")
    p.add_argument("--val-every", type=int, default=250, help="validate and write last.pt every N steps")
    p.add_argument("--in-channels", type=int, default=4, choices=[1, 3, 4])
    p.add_argument(
        "--support-degree",
        type=int,
        help="degree of the support-surface fit under the depth channel (default: --init's, else 2)",
    )
    p.add_argument("--rgb-dropout", type=float, default=0.0, help="share of samples trained with colour blanked")
    p.add_argument(
        "--peaked-quality",
        action="store_true",
        help="quality target peaked at each grasp's centre (Gaussian) instead of 1 over its centre region",
    )
    p.add_argument("--ema-decay", type=float, default=0.0, help="per-step weight averaging; 0 keeps the raw weights")
    p.add_argument("--width-weight", type=float, default=10.0, help="weight of the width head's loss")
    p.add_argument(
        "--object-negatives",
        type=float,
        default=0.0,
        help="weight of a quality term on unlabelled pixels standing above the support (0: off)",
    )
    p.add_argument(
        "--init",
        type=Path,
        help="start from this checkpoint's weights (a new schedule, not --resume); an RGB checkpoint starts an "
        "RGB-D run with its depth filters at zero",
    )
    p.add_argument(
        "--negatives",
        type=float,
        default=0.0,
        help="weight of quality 0 on the rectangles labelled as failing grasps (cneg files; 0: off)",
    )
    p.add_argument(
        "--paste",
        type=float,
        default=0.0,
        help="copy-paste: share of samples with other training objects laid on their table (0: off)",
    )
    p.add_argument("--paste-max", type=int, default=2, help="at most this many objects laid on one sample")
    p.add_argument("--depth-dropout", type=float, default=0.0, help="share of RGB-D samples shown without depth")
    p.add_argument("--crops", type=Path, help="cornell-crops root: RGB-only crops to mix in (and validate on)")
    p.add_argument("--crops-per-batch", type=int, default=0, help="crops in each batch (the rest are RGB-D)")
    p.add_argument("--crop-limit", type=int, help="use only the first N crops (smoke runs)")
    p.add_argument("--workers", type=int, default=1, help="data workers making batches during the step")
    p.add_argument("--precision", choices=["auto", "fp32", "bf16"], default="auto")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--limit", type=int, help="use only the first N scenes (smoke runs)")


def _train_config(args: argparse.Namespace, fold: int | None, out: Path):
    from models.training import TrainConfig

    return TrainConfig(
        data=args.data,
        out=out,
        format=args.format,
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        split=args.split,
        folds=args.folds,
        fold=fold,
        val_fraction=args.val_fraction,
        in_channels=args.in_channels,
        support_degree=args.support_degree,
        rgb_dropout=args.rgb_dropout,
        peaked_quality=args.peaked_quality,
        ema_decay=args.ema_decay,
        width_weight=args.width_weight,
        object_negatives=args.object_negatives,
        negatives=args.negatives,
        paste=args.paste,
        paste_max=args.paste_max,
        init=args.init,
        precision=args.precision,
        device=args.device,
        limit=args.limit,
        depth_dropout=args.depth_dropout,
        crops=args.crops,
        crops_per_batch=args.crops_per_batch,
        crop_limit=args.crop_limit,
        workers=args.workers,
        val_every=args.val_every,
        resume=getattr(args, "resume", False),
    )


def _cmd_train(args: argparse.Namespace) -> int:
    from models.training import train

    summary = train(_train_config(args, args.fold, args.out))
    if not summary:  # another rank of a torchrun: rank 0 reports
        return 0
    print(
        json.dumps(
            {k: summary[k] for k in ("parameters", "best_step", "train_seconds")}
            | ({"test": summary["test"]} if "test" in summary else {}),
            indent=2,
        )
    )
    return 0


def _cmd_crossval(args: argparse.Namespace) -> int:
    from models.crossval import crossval

    configs = [_train_config(args, k, args.out / f"fold{k}") for k in range(args.folds)]
    report = crossval(configs, args.out, command=" ".join(["grasp", *args.argv]))
    if not report:
        return 0
    print(json.dumps({k: v for k, v in report.items() if k != "folds"}, indent=2))
    return 0


def _predictor(model: Path, provider: str | None):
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


def _evaluate_result(args: argparse.Namespace, predictor, parts: dict[str, set[str]]):
    """Crops: only the run's held-out crop scenes when ``--run`` is given (never crops it trained on)."""
    from models.evaluation import evaluate, evaluate_crops

    params = DecodeParams(angle_agreement=args.angle_agreement)
    if args.format == "cornell-crops":
        from models.crops import load_cornell_crops

        crops, _ = load_cornell_crops(args.data, scenes=parts.get("crops"), limit=args.limit)
        return evaluate_crops(predictor, crops, params=params), None
    from models.datasets import load_dataset
    from models.splits import k_fold

    scenes = load_dataset(args.data, args.format, args.limit)
    if args.fold is not None:
        scenes = [scenes[i] for i in k_fold(scenes, args.split, args.folds, args.seed)[args.fold].test]
    return evaluate(predictor, scenes, progress=True, params=params, view=_view(args, predictor)), scenes


def _view(args: argparse.Namespace, predictor) -> View:
    return view_named(args.view, args.view_zoom, getattr(predictor, "any_size", True))


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from models.evaluation import write_grid

    parts = _run_parts(args.run)
    predictor = _predictor(args.model, args.provider)
    result, scenes = _evaluate_result(args, predictor, parts)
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
            from models.evaluation import EvalResult

            result = EvalResult(tuple(r for r in result.scenes if not r.correct) or result.scenes)
        write_grid(result, scenes, args.grid)
        print(f"picture grid: {args.grid}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from export.cli import run_export

    return run_export(args)


RECIPE_FIELDS = ("steps", "lr", "freeze", "replay_per_batch", "negatives", "object_negatives")


def add_recipe_args(p: argparse.ArgumentParser) -> None:
    """The fine-tune recipe's flags, defaults from :class:`models.finetune.FinetuneConfig` (also the benchmarks')."""
    from models.finetune import FREEZE, FinetuneConfig

    d = FinetuneConfig  # the dataclass's field defaults
    p.add_argument("--steps", type=int, default=d.steps, help="optimiser steps (default: %(default)s)")
    p.add_argument("--lr", type=float, default=d.lr, help="peak learning rate, cosine decay (default: %(default)s)")
    p.add_argument(
        "--freeze", choices=FREEZE, default=d.freeze, help="what keeps the base's values (default: %(default)s)"
    )
    p.add_argument("--no-replay", action="store_true", help="train on your scenes alone")
    p.add_argument("--replay-per-batch", type=int, default=d.replay_per_batch, help="(default: %(default)s)")
    p.add_argument(
        "--negatives",
        type=float,
        default=d.negatives,
        help="weight of quality 0 on rectangles marked as failing (cneg; the page's bad marks) (default: %(default)s)",
    )
    p.add_argument(
        "--object-negatives",
        type=float,
        default=d.object_negatives,
        help="weight of quality 0 on unlabelled pixels of the objects (default: %(default)s)",
    )


def recipe_options(args: argparse.Namespace) -> dict[str, object]:
    """The recipe flags of :func:`add_recipe_args` as :class:`models.finetune.FinetuneConfig` fields."""
    return {k: getattr(args, k) for k in RECIPE_FIELDS}


def _cmd_finetune(args: argparse.Namespace) -> int:
    from models.finetune import FinetuneConfig, finetune

    result = finetune(
        FinetuneConfig(
            data=args.data,
            out=args.out,
            format=args.format,
            base=args.base,
            replay=None if args.no_replay else args.replay,
            version=args.version,
            seed=args.seed,
            workers=args.workers,
            device=args.device,
            **recipe_options(args),
        )
    )
    if result:
        print(json.dumps({k: v for k, v in result.items() if k != "config"}, indent=2))
        print(f"serve it: GRASP_MODEL_PATH={Path(args.out) / 'model.onnx'} grasp serve")
    return 0


def _add_finetune_args(p: argparse.ArgumentParser) -> None:
    from models.finetune import DEFAULT_BASE

    p.add_argument("--data", type=Path, required=True, help="your labelled scenes (see README: Your own objects)")
    p.add_argument("--out", type=Path, required=True, help="run directory: model.pt, model.onnx, finetune.json")
    p.add_argument("--format", default="cornell", choices=["cornell", "jacquard", "jacquard-stereo"])
    p.add_argument(
        "--from",
        dest="base",
        type=Path,
        default=DEFAULT_BASE,
        help="checkpoint to start from (default: the shipped model)",
    )
    add_recipe_args(p)
    p.add_argument(
        "--replay", type=Path, default=DEFAULT_CORNELL_ROOT, help="base training scenes mixed in (default: %(default)s)"
    )
    p.add_argument("--version", help="version written into the model (default: BASE_VERSION+ft.FOLDER)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")


def _cmd_serve(args: argparse.Namespace) -> int:
    from service.server import serve

    return serve(host=args.host, port=args.port, model=args.model)


def _cmd_ros2(args: argparse.Namespace) -> int:
    try:
        from service.ros2.bridge import AnswerOptions, ros2_bridge
    except ImportError as exc:
        print(f"grasp ros2: needs the ros2 extra (pip install '.[ros2]'): {exc}", file=sys.stderr)
        return 2
    from service.ros2.discovery import Discovery
    from service.ros2.topics import Topics
    from service.server import serve

    layout = Topics.legacy() if args.legacy_topics else Topics()
    names = {
        k: getattr(args, k) for k in ("colour", "depth", "info", "grasps", "detections", "detections_3d", "markers")
    }
    topics = layout.remapped(**names, colour_transport=args.color_transport, depth_transport=args.depth_transport)
    discovery = Discovery.from_env(domain_id=args.domain_id)
    bridge = ros2_bridge(topics, AnswerOptions(args.top_k, args.min_quality), discovery, args.ros_distro)
    return serve(host=args.host, port=args.port, model=args.model, attachments=[bridge])


def _add_ros2_args(p: argparse.ArgumentParser) -> None:
    from service.ros2.discovery import GID_OCTETS
    from service.ros2.topics import COLOUR_TRANSPORTS, DEPTH_TRANSPORTS, Topics

    new, old = Topics(), Topics.legacy()
    p.add_argument(
        "--legacy-topics",
        action="store_true",
        help=f"realsense2_camera before 4.55: {old.colour}, {old.depth}, {old.info}",
    )
    p.add_argument("--color", dest="colour", help=f"colour topic, rgb8 or bgr8 (default: {new.colour})")
    p.add_argument("--depth", help=f"aligned depth, 16UC1 mm or 32FC1 m (default: {new.depth})")
    p.add_argument("--camera-info", dest="info", help=f"the colour camera's intrinsics (default: {new.info})")
    p.add_argument("--color-transport", choices=COLOUR_TRANSPORTS, default="raw", help="compressed: TOPIC/compressed")
    p.add_argument(
        "--depth-transport", choices=DEPTH_TRANSPORTS, default="raw", help="compressedDepth: TOPIC/compressedDepth"
    )
    p.add_argument("--grasps", help=f"geometry_msgs/PoseArray out (default: {new.grasps})")
    p.add_argument("--detections-3d", help=f"vision_msgs/Detection3DArray out (default: {new.detections_3d})")
    p.add_argument("--detections", help=f"vision_msgs/Detection2DArray out (default: {new.detections})")
    p.add_argument("--markers", help=f"visualization_msgs/MarkerArray out (default: {new.markers})")
    p.add_argument("--top-k", type=int, default=5, help="grasps per frame (spread over objects first)")
    p.add_argument("--min-quality", type=float, default=0.0)
    p.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID, else 0)")
    p.add_argument(
        "--ros-distro", choices=sorted(GID_OCTETS), default="jazzy", help="ros_discovery_info's layout (jazzy: Iron on)"
    )
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--model", type=Path)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="grasp", description="Res-CNN grasp detection: train, evaluate, export, serve"
    )
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train one model (one fold, or all scenes)")
    _add_train_args(p)
    p.add_argument("--fold", type=int, help="hold out this test fold; omit to train on every scene")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("crossval", help="k-fold cross-validation: train and test every fold")
    _add_train_args(p)
    p.set_defaults(func=_cmd_crossval)

    p = sub.add_parser("finetune", help="adapt a model to your own labelled scenes; writes model.pt + model.onnx")
    _add_finetune_args(p)
    p.set_defaults(func=_cmd_finetune)

    p = sub.add_parser("evaluate", help="rectangle-metric accuracy of a checkpoint or ONNX file")
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--model", type=Path, default=DEFAULT_ONNX, help=".pt checkpoint or .onnx file")
    p.add_argument("--format", default="cornell", choices=["cornell", "jacquard", "jacquard-stereo", "cornell-crops"])
    p.add_argument("--run", type=Path, help="a training run: split the score into its train/validation scenes")
    p.add_argument(
        "--angle-agreement",
        type=float,
        default=DecodeParams().angle_agreement,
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
    p.add_argument(
        "--view-zoom",
        type=float,
        default=ObjectView.zoom,
        help="the object and table views' zoom over the frame's square",
    )
    p.add_argument("--json", type=Path, help="write the result as JSON here")
    p.add_argument("--grid", type=Path, help="write a PNG grid of predicted (red) vs true (green) grasps")
    p.add_argument("--grid-failures", action="store_true", help="draw only the scenes the model got wrong")
    p.add_argument("--split", choices=["image", "object"], default="object")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--fold", type=int, help="evaluate only this fold's test scenes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int)
    p.add_argument("--provider", help="onnxruntime execution provider for .onnx models")
    p.set_defaults(func=_cmd_evaluate)

    from export.cli import add_export_args

    p = sub.add_parser("export", help="PyTorch checkpoint -> ONNX (fp32 or int8), with metadata")
    add_export_args(p)
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("serve", help="run the HTTP service")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--model", type=Path)
    p.set_defaults(func=_cmd_serve)

    p = sub.add_parser("ros2", help="answer ROS 2 camera topics with grasp topics over DDS (and serve HTTP too)")
    _add_ros2_args(p)
    p.set_defaults(func=_cmd_ros2)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # recorded in results files
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError) as exc:
        print(f"grasp {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
