"""Does showing objects larger help? The default view against a view centred on what stands up.

The default view shows the network the frame's short-side square (a Cornell frame's 480 px at
224: 0.47 input px per frame px, objects 30-60 input px wide). The object view
(:class:`models.preprocess.ObjectView`) is chosen from the frame's depth: a square of the short
side / ``--zoom`` around what stands more than ``--min-height`` above a degree-``--view-degree``
support fit, sent as an ``roi`` exactly as a robot would send one. The centred square of the same
size is measured beside it: how much of a gain is the scale, how much the choice of centre.

    python -m benchmarks.object_view --model runs/x/best.pt --data ../shared/data/cornell --json out.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from models.datasets import DEFAULT_CORNELL_ROOT, Scene, load_dataset
from models.geometry import DecodeParams, grasp_matches
from models.pipeline import Predictor, grasps_from_maps, prepare_view
from models.support import OBJECT_HEIGHT_M
from models.views import ObjectView, frame_square, object_roi


def accuracy(predictor: Predictor, scenes: list[Scene], view: ObjectView | None, centred: bool = False) -> dict:
    correct, view_ms = [], []
    for s in scenes:
        t0 = time.perf_counter()
        roi = None if view is None else object_roi(s.depth, view, centred)
        view_ms.append((time.perf_counter() - t0) * 1e3)
        p = prepare_view(s.rgb, s.depth, predictor.info.spec, roi=roi).prepared
        maps = tuple(h[0] for h in predictor.predict(p.tensor[None]))
        best = grasps_from_maps(maps, p, predictor.info, s.depth.shape, DecodeParams(top_k=1)).grasps[0]
        correct.append(bool(grasp_matches(best, s.grasps)))
    return {
        "n": len(scenes),
        "correct": int(sum(correct)),
        "failed": [s.name for s, ok in zip(scenes, correct, strict=True) if not ok],
        "view_ms_p50": float(np.median(view_ms)),
    }


def view_picture(scenes: list[Scene], view: ObjectView, columns: int = 4) -> np.ndarray:
    """Frames with the object view drawn (red) beside the default view (grey), a quarter size each."""
    tiles = []
    for s in scenes:
        img = np.ascontiguousarray(s.rgb[..., ::-1])
        for (x, y, vw, vh), colour, thickness in (
            (frame_square(s.depth.shape), (160, 160, 160), 3),
            (object_roi(s.depth, view), (0, 0, 255), 4),
        ):
            cv2.rectangle(img, (x, y), (x + vw, y + vh), colour, thickness)
        h, w = s.depth.shape
        tiles.append(cv2.resize(img, (w // 2, h // 2)))
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    return np.vstack([np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)])


def _predictor(path: Path) -> Predictor:
    if path.suffix == ".onnx":
        from service.engine import OnnxEngine

        return OnnxEngine.from_path(path)
    from models.checkpoint import TorchPredictor

    return TorchPredictor.from_checkpoint(path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.object_view", description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    parser.add_argument("--format", default="cornell", choices=["cornell", "jacquard", "jacquard-stereo"])
    parser.add_argument("--scenes", help="comma-separated scene names to keep (e.g. a run's validation scenes)")
    parser.add_argument("--zoom", type=float, nargs="+", default=[1.2, 1.4])
    parser.add_argument("--min-height", type=float, default=OBJECT_HEIGHT_M, help="metres above the support")
    parser.add_argument("--view-degree", type=int, default=ObjectView.support_degree, help="support fit's degree")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path, help="draw the first zoom's object view on every 8th scene here")
    args = parser.parse_args(argv)
    scenes = load_dataset(args.data, args.format)
    if args.scenes:
        keep = set(args.scenes.split(","))
        scenes = [s for s in scenes if s.name in keep]
    predictor = _predictor(args.model)
    report = {"model": str(args.model), "data": str(args.data), "format": args.format, "views": {}}
    views = [("default", None, False)]
    for zoom in args.zoom:
        view = ObjectView(zoom, args.min_height, args.view_degree)
        views += [(f"centred x{zoom:g}", view, True), (f"object x{zoom:g}", view, False)]
    for name, view, centred in views:
        report["views"][name] = r = accuracy(predictor, scenes, view, centred)
        print(f"{name}: {r['correct']}/{r['n']} (view choice {r['view_ms_p50']:.2f} ms p50)")
    if args.png:
        cv2.imwrite(
            str(args.png), view_picture(scenes[::8], ObjectView(args.zoom[0], args.min_height, args.view_degree))
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
