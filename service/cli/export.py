"""`grasp export`: checkpoint -> fp32 ONNX (parity-checked on real frames) -> optional INT8 and Triton repository."""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from models.datasets import DEFAULT_CORNELL_ROOT
from models.views import ObjectView, TableView

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("export", help="PyTorch checkpoint -> ONNX (fp32 or int8), with metadata")
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True, help="ONNX file to write")
    p.add_argument("--int8", action="store_true", help="write a static INT8 (QDQ) model, calibrated on --calib")
    p.add_argument(
        "--calib", type=Path, default=DEFAULT_CORNELL_ROOT, help="real Cornell frames for calibration and parity"
    )
    p.add_argument("--calib-frames", type=int, default=32)
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--dynamic-batch", action="store_true", help="dynamic batch axis instead of a fixed 1")
    p.add_argument(
        "--fixed-size",
        action="store_true",
        help="a fixed 224 x 224 input (the default takes any multiple of 8: the table view of clutter needs it)",
    )
    p.add_argument(
        "--version", help="model version written into the metadata (default: the one the checkpoint carries)"
    )
    p.add_argument("--no-parity", action="store_true", help="skip the fp32 parity check on real frames")
    p.add_argument("--triton", type=Path, metavar="REPO_DIR", help="also write a Triton model repository here")
    return p


def _parity(args: argparse.Namespace, engine, scenes) -> None:
    """The fp32 file against the checkpoint, through every view it will be served with; refuses a mismatch."""
    from export.parity import compare
    from models.checkpoint import TorchPredictor

    reference = TorchPredictor.from_checkpoint(args.checkpoint)
    views = {"object": ObjectView()} | ({} if args.fixed_size else {"table": TableView()})
    for name, view in views.items():
        report = compare(reference, engine, scenes, view=view)
        grasps = f"{report.grasps_identical}/{report.frames}"
        print(json.dumps({"view": name, "parity_max_abs": report.max_abs, "grasps_identical": grasps}))
        if not report.ok():
            raise ValueError(f"fp32 ONNX disagrees with the checkpoint through the {name} view: {report}")


def run(args: argparse.Namespace) -> int:
    from export.onnx_export import export_checkpoint
    from models.datasets import load_cornell
    from service.engine import OnnxEngine

    needs_frames = args.int8 or not args.no_parity
    scenes = load_cornell(args.calib, limit=args.calib_frames)[0] if needs_frames else []
    with tempfile.TemporaryDirectory() as tmp:
        fp32 = Path(tmp) / "fp32.onnx" if args.int8 else args.out
        export_checkpoint(
            args.checkpoint,
            fp32,
            version=args.version,
            opset=args.opset,
            dynamic_batch=args.dynamic_batch,
            dynamic_size=not args.fixed_size,
        )
        engine = OnnxEngine.from_path(fp32, providers=["cpu"])
        if not args.no_parity:
            _parity(args, engine, scenes)
        if args.int8:
            from export.quantize import quantize_int8

            views = [ObjectView()] if args.fixed_size else [ObjectView(), TableView()]
            quantize_int8(fp32, args.out, scenes, engine.info.spec, views)
    print(f"wrote {args.out}")
    if args.triton:
        from export.triton import write_triton_repository

        print(f"wrote Triton repository {write_triton_repository(args.out, args.triton)}")
    return 0
