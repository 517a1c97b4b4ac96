"""Loaders for the real Cornell and Jacquard files.

Real files have quirks (CRLF line ends, ``NaN`` corners, truncated lines, unreadable images).
A loader keeps every scene it can use, drops what it cannot, and says what it dropped and why:
a silently shrinking dataset reads as a better or worse model.
"""

from __future__ import annotations

import csv
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from models.geometry import Grasp, wrap_angle

__all__ = [
    "DATA_ROOT",
    "DEFAULT_CORNELL_ROOT",
    "DEFAULT_CROPS_ROOT",
    "DEFAULT_JACQUARD_ROOT",
    "LAYOUTS",
    "OUTCOMES_SUFFIX",
    "LoadReport",
    "Scene",
    "cornell_objects",
    "cornell_scene",
    "load_cornell",
    "load_dataset",
    "load_jacquard",
    "load_with_report",
    "read_depth",
    "read_rgb",
    "valid_grasp",
]

log = logging.getLogger(__name__)

_REPO = Path(__file__).resolve().parent.parent
# The shared data beside a checkout (../shared/data); GRASP_DATA_ROOT moves all of it, GRASP_*_ROOT one set.
DATA_ROOT = Path(os.environ.get("GRASP_DATA_ROOT", _REPO.parent / "shared" / "data"))
DEFAULT_CORNELL_ROOT = Path(os.environ.get("GRASP_CORNELL_ROOT", DATA_ROOT / "cornell"))
DEFAULT_JACQUARD_ROOT = Path(os.environ.get("GRASP_JACQUARD_ROOT", DATA_ROOT / "jacquard"))
DEFAULT_CROPS_ROOT = Path(os.environ.get("GRASP_CROPS_ROOT", DATA_ROOT / "cornell-crops"))
OBJECT_MAP = Path(__file__).resolve().parent / "data" / "cornell_objects.csv"
# ``pcdNNNNoutcomes.json`` beside a Cornell-layout scene: its rectangles are a robot's tries (service.dataset)
OUTCOMES_SUFFIX = "outcomes.json"


@dataclass
class Scene:
    """One RGB-D frame and its positive grasp rectangles, in the frame's own pixels."""

    name: str
    object_id: str | None
    rgb: np.ndarray  # (H, W, 3) uint8, RGB order
    depth: np.ndarray  # (H, W) float32, metres; NaN where the sensor had no reading
    grasps: list[Grasp]
    negatives: list[Grasp] = field(default_factory=list)  # rectangles labelled as failing grasps (cneg)
    # labelled only where a robot tried (an outcomes scene): an unlabelled pixel on an object is not known
    # to be a bad grasp, as it is on a scene labelled whole
    partial: bool = False


@dataclass
class LoadReport:
    """What a loader kept and what it dropped, with reasons a person can act on."""

    root: Path
    scenes: int = 0
    skipped_scenes: list[str] = field(default_factory=list)
    skipped_grasps: list[str] = field(default_factory=list)

    def log(self) -> None:
        log.info("%s: %d scenes loaded", self.root, self.scenes)
        for msg in self.skipped_scenes:
            log.warning("skipped scene: %s", msg)
        if self.skipped_grasps:
            log.warning("skipped %d grasp rectangles, e.g. %s", len(self.skipped_grasps), self.skipped_grasps[0])


def read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: not a readable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth(path: Path, invalid_below: float = 0.0) -> np.ndarray:
    """Depth in metres, with invalid readings (<= ``invalid_below``, inf) set to NaN."""
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise ValueError(f"{path}: not a readable TIFF")
    if depth.ndim != 2:
        raise ValueError(f"{path}: depth must have one channel, got shape {depth.shape}")
    depth = depth.astype(np.float32)
    depth[~np.isfinite(depth) | (depth <= invalid_below)] = np.nan
    return depth


def valid_grasp(g: Grasp) -> bool:
    """Finite, and more than a pixel along the opening and the jaw."""
    return all(math.isfinite(v) for v in (*g.center, g.angle, g.width, g.jaw_size)) and g.width > 1 and g.jaw_size > 1


def _cornell_rectangles(path: Path, report: LoadReport) -> list[Grasp]:
    values = path.read_text().split()  # split() also swallows the files' CRLF line ends
    grasps = []
    usable = len(values) // 8 * 8
    if usable != len(values):
        report.skipped_grasps.append(f"{path.name}: {len(values) - usable} trailing numbers of an incomplete rectangle")
    for i in range(0, usable, 8):
        try:
            corners = np.array([float(v) for v in values[i : i + 8]]).reshape(4, 2)
        except ValueError:
            report.skipped_grasps.append(f"{path.name}: rectangle {i // 8}: non-numeric value")
            continue
        g = Grasp.from_corners(corners) if np.isfinite(corners).all() else None
        if g is None or not valid_grasp(g):
            report.skipped_grasps.append(f"{path.name}: rectangle {i // 8}: NaN or degenerate corners")
            continue
        grasps.append(g)
    return grasps


def cornell_objects(path: Path = OBJECT_MAP) -> dict[str, str]:
    with path.open() as f:
        return {row["scene"]: row["object"] for row in csv.DictReader(f)}


def _collect(
    root: Path,
    pattern: str,
    suffix: str,
    build: Callable[[Path, str, LoadReport], Scene],
    limit: int | None,
    negatives_only: bool = False,
) -> tuple[list[Scene], LoadReport]:
    """Every ``pattern`` file under ``root`` made into a scene by ``build``; unusable ones reported.

    A scene needs a positive rectangle, or with ``negatives_only`` at least a failing one.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root {root} does not exist")
    report = LoadReport(root)
    scenes = []
    for rgb_path in sorted(root.rglob(pattern)):
        name = rgb_path.name[: -len(suffix)]
        try:
            scene = build(rgb_path, name, report)
        except (OSError, ValueError) as exc:
            report.skipped_scenes.append(f"{name}: {exc}")
            continue
        if scene.rgb.shape[:2] != scene.depth.shape:
            report.skipped_scenes.append(f"{name}: rgb {scene.rgb.shape[:2]} and depth {scene.depth.shape} differ")
            continue
        if not scene.grasps and not (negatives_only and scene.negatives):
            wanted = "grasp rectangle, good or failing" if negatives_only else "grasp rectangle"
            report.skipped_scenes.append(f"{name}: no usable {wanted}")
            continue
        scenes.append(scene)
        if limit is not None and len(scenes) >= limit:
            break
    report.scenes = len(scenes)
    report.log()
    return scenes, report


def cornell_scene(rgb_path: Path, report: LoadReport, object_id: str | None = None) -> Scene:
    """One Cornell-layout scene from its colour file ``pcdNNNNr.png`` and the files beside it:
    ``d.tiff``, ``cpos.txt``, ``cneg.txt`` where there is one, and ``outcomes.json`` (:data:`OUTCOMES_SUFFIX`),
    whose presence makes the scene ``partial``. Unusable rectangles are skipped into ``report``."""
    name = rgb_path.name.removesuffix("r.png")
    negatives = rgb_path.with_name(f"{name}cneg.txt")
    return Scene(
        name=name,
        object_id=object_id,
        rgb=read_rgb(rgb_path),
        depth=read_depth(rgb_path.with_name(f"{name}d.tiff")),
        grasps=_cornell_rectangles(rgb_path.with_name(f"{name}cpos.txt"), report),
        negatives=_cornell_rectangles(negatives, report) if negatives.exists() else [],
        partial=rgb_path.with_name(f"{name}{OUTCOMES_SUFFIX}").is_file(),
    )


def load_cornell(
    root: Path = DEFAULT_CORNELL_ROOT, limit: int | None = None, negatives_only: bool = False
) -> tuple[list[Scene], LoadReport]:
    """All scenes under ``root`` (any folder depth), as ``pcdNNNNr.png`` / ``d.tiff`` / ``cpos.txt``
    (and ``cneg.txt``, the failing grasps, where a scene has one). A scene with ``outcomes.json``
    beside it (:data:`OUTCOMES_SUFFIX`) is ``partial``: labelled only where the robot tried.

    ``negatives_only`` also keeps scenes whose only rectangles are failing ones: a robot's missed
    attempts are labels too (a fine-tune's own folder asks for them; the public data never does,
    where an empty ``cpos.txt`` is a broken scene).
    """
    objects = cornell_objects()

    def build(rgb_path: Path, name: str, report: LoadReport) -> Scene:
        return cornell_scene(rgb_path, report, objects.get(name))

    return _collect(root, "pcd*r.png", "r.png", build, limit, negatives_only)


def _jacquard_grasps(path: Path, report: LoadReport) -> list[Grasp]:
    grasps = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.strip().split(";")
        if not line.strip():
            continue
        try:
            x, y, theta, opening, jaw = (float(p) for p in parts)
        except ValueError:
            report.skipped_grasps.append(f"{path.name}:{n}: expected x;y;theta;opening;jaw, got {line.strip()!r}")
            continue
        # Jacquard's theta is the opening direction in image axes (y down), in degrees.
        g = Grasp(center=(x, y), angle=wrap_angle(math.radians(theta)), width=opening, jaw_size=jaw)
        if not valid_grasp(g):
            report.skipped_grasps.append(f"{path.name}:{n}: NaN or degenerate grasp")
            continue
        grasps.append(g)
    return grasps


def load_jacquard(
    root: Path = DEFAULT_JACQUARD_ROOT, depth: str = "perfect", limit: int | None = None
) -> tuple[list[Scene], LoadReport]:
    """Jacquard samples: ``<object>/<n>_<object>_RGB.png`` with ``_perfect_depth`` or ``_stereo_depth``."""
    if depth not in ("perfect", "stereo"):
        raise ValueError(f"depth must be 'perfect' or 'stereo', got {depth!r}")

    def build(rgb_path: Path, stem: str, report: LoadReport) -> Scene:
        return Scene(
            name=stem,
            object_id=rgb_path.parent.name,
            rgb=read_rgb(rgb_path),
            depth=read_depth(rgb_path.with_name(f"{stem}_{depth}_depth.tiff")),
            grasps=_jacquard_grasps(rgb_path.with_name(f"{stem}_grasps.txt"), report),
        )

    return _collect(root, "*_RGB.png", "_RGB.png", build, limit)


LAYOUTS = {  # format -> (the colour file every scene has, what a scene is, for error messages)
    "cornell": ("pcd*r.png", "pcdNNNNr.png + pcdNNNNd.tiff (depth, metres) + pcdNNNNcpos.txt (rectangles)"),
    "jacquard": ("*_RGB.png", "N_NAME_RGB.png + N_NAME_perfect_depth.tiff + N_NAME_grasps.txt"),
    "jacquard-stereo": ("*_RGB.png", "N_NAME_RGB.png + N_NAME_stereo_depth.tiff + N_NAME_grasps.txt"),
}


def load_with_report(
    root: Path, fmt: str, limit: int | None = None, negatives_only: bool = False
) -> tuple[list[Scene], LoadReport]:
    """Dispatch on ``cornell`` / ``jacquard`` (``jacquard-stereo`` for the simulated stereo depth).

    ``negatives_only``: see :func:`load_cornell` (Jacquard has no failing rectangles).
    """
    if fmt == "cornell":
        return load_cornell(root, limit, negatives_only)
    if fmt in ("jacquard", "jacquard-stereo"):
        return load_jacquard(root, "stereo" if fmt.endswith("stereo") else "perfect", limit)
    raise ValueError(f"unknown dataset format {fmt!r}: expected one of {sorted(LAYOUTS)}")


def load_dataset(root: Path, fmt: str, limit: int | None = None, negatives_only: bool = False) -> list[Scene]:
    return load_with_report(root, fmt, limit, negatives_only)[0]
