"""How flat does the depth channel make the table? Height above the support fit, by fit degree.

The depth channel is height above a robust polynomial fit of the support surface. Where the fit
cannot follow the table, the table itself shows height: on Cornell's range depth a quadratic
leaves a ridge of 1-2 cm, as tall as sunglasses or a marker, which the network has to learn to
ignore and which marks "standing" pixels that are table. For each degree this reports, over real
scenes: the share of the view within 1 cm of the fit, the median height at the labelled grasp
centres (on the objects), the pixels more than ``OBJECT_HEIGHT_M`` up, and the fit's cost; and
draws the height maps of a few scenes side by side.

    python -m benchmarks.support_surface --json benchmarks/results/support_surface.json \\
        --png benchmarks/results/support_surface.png
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from models.datasets import DEFAULT_CORNELL_ROOT, Scene, load_dataset
from models.geometry import transform_grasps
from models.preprocess import InputSpec, depth_channel
from models.support import OBJECT_HEIGHT_M
from models.views import view_matrix

TABLE_BAND_M = 0.01
COLOUR_RANGE_M = (-0.01, 0.04)  # the height maps' colour scale: blue 1 cm below the fit to red 4 cm above


def scene_heights(scene: Scene, spec: InputSpec) -> tuple[np.ndarray, float]:
    """The view's height above the fit (metres) and the milliseconds the depth channel took."""
    m = view_matrix(scene.depth.shape, spec.size)
    t0 = time.perf_counter()
    channel = depth_channel(scene.depth, spec, m)
    return channel * spec.depth_range_m, (time.perf_counter() - t0) * 1e3


def label_centre_heights(scene: Scene, height: np.ndarray, spec: InputSpec) -> np.ndarray:
    m = view_matrix(scene.depth.shape, spec.size)
    xy = np.array([g.center for g in transform_grasps(scene.grasps, m)]).round().astype(int)
    xy = xy.clip(0, spec.size - 1)
    return height[xy[:, 1], xy[:, 0]]


def measure(scenes: list[Scene], degree: int) -> dict:
    spec = InputSpec(support_degree=degree)
    flat, on_object, standing, ms = [], [], [], []
    for s in scenes:
        h, t = scene_heights(s, spec)
        flat.append(float(np.mean(np.abs(h) < TABLE_BAND_M)))
        on_object.append(float(np.median(label_centre_heights(s, h, spec))))
        standing.append(int((h > OBJECT_HEIGHT_M).sum()))
        ms.append(t)
    return {
        "degree": degree,
        "n": len(scenes),
        "view_within_1cm_median": float(np.median(flat)),
        "label_centre_height_cm_median": 100 * float(np.median(on_object)),
        "label_centre_height_cm_p10": 100 * float(np.percentile(on_object, 10)),
        "standing_px_median": int(np.median(standing)),
        "depth_channel_ms_p50": float(np.median(ms)),
    }


def height_picture(scenes: list[Scene], degrees: list[int]) -> np.ndarray:
    """Rows: scenes (RGB view, then one height map per degree); colour from 1 cm below to 4 cm above."""
    lo, hi = COLOUR_RANGE_M
    rows = []
    for s in scenes:
        spec = InputSpec(support_degree=degrees[0])
        m = view_matrix(s.depth.shape, spec.size)
        tiles = [cv2.warpAffine(s.rgb, m, (spec.size, spec.size))[..., ::-1]]
        for d in degrees:
            h, _ = scene_heights(s, InputSpec(support_degree=d))
            scaled = (np.clip((h - lo) / (hi - lo), 0, 1) * 255).astype(np.uint8)
            tile = cv2.applyColorMap(scaled, cv2.COLORMAP_JET)
            cv2.putText(tile, f"degree {d}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
            tiles.append(tile)
        rows.append(np.hstack(tiles))
    return np.vstack(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--format", default="cornell")
    p.add_argument("--degrees", type=int, nargs="+", default=[2, 3, 4, 6])
    p.add_argument("--show", nargs="+", default=["pcd0100", "pcd0135", "pcd0156"], help="scenes drawn in the PNG")
    p.add_argument("--limit", type=int, help="the first N scenes only (smoke runs)")
    p.add_argument("--json", type=Path)
    p.add_argument("--png", type=Path)
    args = p.parse_args(argv)
    scenes = load_dataset(args.data, args.format, args.limit)
    rows = [measure(scenes, d) for d in args.degrees]
    for r in rows:
        print(json.dumps(r))
    if args.json:
        args.json.write_text(json.dumps({"data": str(args.data), "format": args.format, "degrees": rows}, indent=1))
    if args.png:
        shown = [s for s in scenes if s.name in set(args.show)] or scenes[:3]
        cv2.imwrite(str(args.png), height_picture(shown, args.degrees))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
