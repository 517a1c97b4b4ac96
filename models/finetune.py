"""`grasp finetune`: the shipped model adapted to a user's own labelled scenes, in minutes on a CPU.

A fine-tune is a short training run (:func:`models.training.loop.train`) that starts from a
checkpoint, keeps its input spec and jaw size, trains on every scene in the user's folder (there
is no validation part: with one or two scenes there is nothing to spare), and writes
``RUN/model.pt``, whose info names the base model, the fine-tune's own version and the data it
saw (`grasp finetune` then exports it to ``RUN/model.onnx``, what the service loads). The
defaults are the recipe measured in ``benchmarks/teach.py`` (docs/measurements.md).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from models.datasets import DEFAULT_CORNELL_ROOT, LAYOUTS, Scene, load_with_report
from models.flags import add_config_flags, config_values
from models.modelinfo import checkpoint_version, scene_digest
from models.shipped import SHIPPED_CHECKPOINT
from models.training.config import FREEZE, TrainConfig

__all__ = [
    "RECIPE_HELP",
    "FinetuneConfig",
    "add_recipe_flags",
    "default_replay",
    "finetune",
    "learned_version",
    "recipe_options",
    "user_scenes",
]

log = logging.getLogger(__name__)

# The recipe's options as flags (`grasp finetune`, benchmarks/teach.py): name -> help; defaults are the fields'.
RECIPE_HELP = {
    "steps": "optimiser steps",
    "lr": "peak learning rate, cosine decay",
    "freeze": "what keeps the base's values",
    "replay_per_batch": "the base's training scenes in each batch",
    "negatives": "weight of quality 0 on rectangles marked as failing (cneg; the page's bad marks)",
    "object_negatives": "weight of quality 0 on unlabelled pixels of the objects",
    "l2sp": "weight of the squared distance of the trained weights from the base's (L2-SP); 0: off",
    "interpolation": "the fine-tune's share of the final weights, the rest the base's (WiSE-FT); 1: the fine-tune",
}


@dataclass(frozen=True)
class FinetuneConfig:
    data: Path
    out: Path
    format: str = "cornell"
    base: Path = SHIPPED_CHECKPOINT
    steps: int = 600  # chosen with benchmarks/teach.py (docs/measurements.md, "Teaching it your objects")
    batch_size: int = 8
    lr: float = 2e-4
    freeze: str = "bn"  # see models.training.start.freeze
    replay: Path | None = DEFAULT_CORNELL_ROOT  # the base's training scenes, mixed in against forgetting
    replay_per_batch: int = 4
    negatives: float = 1.0  # weight of quality 0 on the rectangles marked as failing (cneg, the page's "bad")
    object_negatives: float = 10.0  # quality 0 on unlabelled pixels standing on the table, as the base learnt it
    l2sp: float = 0.0  # see models.training.loss.l2_sp
    # halfway between base and fine-tune (benchmarks/teach.py, docs/teaching.md "Learning from outcomes"):
    # no worse than the fine-tune anywhere measured, less forgetting; see models.training.blend
    interpolation: float = 0.5
    version: str | None = None  # default: its own, from the base and the frames it learned from (learned_version)
    seed: int = 0
    workers: int = 1
    device: str = "auto"

    def __post_init__(self) -> None:
        if self.format not in LAYOUTS:
            raise ValueError(f"--format must be one of {sorted(LAYOUTS)}, got {self.format!r}")
        if self.freeze not in FREEZE:
            raise ValueError(f"--freeze must be one of {FREEZE}, got {self.freeze!r}")
        if self.steps < 1 or self.lr <= 0:
            raise ValueError(f"steps and learning rate must be positive, got {self.steps} and {self.lr}")
        if not 0.0 <= self.interpolation <= 1.0 or self.l2sp < 0:
            raise ValueError(f"interpolation must be in [0, 1] and l2sp >= 0, got {self.interpolation}, {self.l2sp}")
        if self.negatives < 0 or self.object_negatives < 0:
            raise ValueError(f"negative weights must be >= 0, got {self.negatives} and {self.object_negatives}")
        if self.replay is not None and not Path(self.replay).is_dir():
            raise FileNotFoundError(
                f"replay data {self.replay} does not exist: point --replay at the base model's training "
                "scenes (Cornell layout), or pass --no-replay"
            )


def add_recipe_flags(parser: argparse.ArgumentParser) -> None:
    """The recipe's flags (`grasp finetune`, the teaching benchmarks), defaults from :class:`FinetuneConfig`."""
    add_config_flags(parser, FinetuneConfig, RECIPE_HELP, {"freeze": FREEZE})
    parser.add_argument("--no-replay", action="store_true", help="train on your scenes alone")


def recipe_options(args: argparse.Namespace) -> dict[str, object]:
    """The flags of :func:`add_recipe_flags` as :class:`FinetuneConfig` fields (``--no-replay`` is the caller's)."""
    return config_values(args, RECIPE_HELP)


def user_scenes(root: Path, fmt: str) -> list[Scene]:
    """Every scene of the user's folder, or an error that says what is wrong with it.

    Stricter than the dataset loaders, which skip and report bad scenes: with a handful of frames
    each one matters, so one that cannot be read stops the run instead of silently going missing.
    A scene labelled only with failing grasps (a robot's missed attempts) is one to learn from.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"--data {root}: no such folder")
    pattern, layout = LAYOUTS[fmt]
    if not any(root.rglob(pattern)):
        files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())
        seen = f"it holds {len(files)} files, e.g. {files[:4]}" if files else "it is empty"
        other = [f for f, (pat, _) in LAYOUTS.items() if any(root.rglob(pat))]
        hint = f"; these look like {other[0]} scenes: try --format {other[0]}" if other else ""
        raise ValueError(f"--data {root}: no {fmt} scenes: each scene is {layout}; {seen}{hint}")
    scenes, report = load_with_report(root, fmt, negatives_only=True)
    if report.skipped_scenes:
        raise ValueError(
            f"--data {root}: {len(report.skipped_scenes)} of {len(report.skipped_scenes) + len(scenes)} scenes "
            f"cannot be used; fix or remove them: {report.skipped_scenes}"
        )
    return scenes


def learned_version(base_version: str, base_sha256: str, scenes: list[Scene]) -> str:
    """A fine-tune's own version: the base's, then ``ft.`` and 8 hex digits of what it learned from (the base
    file and every frame's fingerprint). Two rounds on two archives are two versions even though every
    archive unpacks to ``dataset/``; a fine-tune of a fine-tune adds its own part after its base's."""
    frames = sorted(scene_digest(s.rgb) for s in scenes)
    learned = hashlib.sha256(json.dumps([base_sha256, frames]).encode()).hexdigest()[:8]
    return f"{base_version}{'.' if '+' in base_version else '+'}ft.{learned}"


REPLAY_SYNTH_SCENES = 64  # made when the base's own scenes are not on this machine


def default_replay(out: Path, cornell: Path = DEFAULT_CORNELL_ROOT) -> Path:
    """What a fine-tune replays against forgetting when the caller names nothing: the base's Cornell scenes
    where they are (``../shared/data/cornell``), else `grasp synth` scenes made into ``OUT/replay`` (seeded,
    so the same files every time): the generator ships with the code, the shared data does not."""
    if Path(cornell).is_dir():
        return Path(cornell)
    from models.synth.writer import write_scenes

    root = Path(out) / "replay"
    if len(list(root.glob("pcd*r.png"))) < REPLAY_SYNTH_SCENES:
        log.warning(
            "no base training scenes at %s: replaying %d grasp synth scenes made into %s",
            cornell,
            REPLAY_SYNTH_SCENES,
            root,
        )
        for _ in write_scenes(root, REPLAY_SYNTH_SCENES, seed=0):
            pass
    return root


def _train_config(cfg: FinetuneConfig) -> TrainConfig:
    return TrainConfig(
        data=cfg.data,
        out=Path(cfg.out) / "train",
        format=cfg.format,
        steps=cfg.steps,
        batch_size=cfg.batch_size,
        lr=cfg.lr,
        seed=cfg.seed,
        fold=None,
        val_fraction=0.0,
        val_every=max(1, cfg.steps // 3),
        init=cfg.base,
        freeze=cfg.freeze,
        replay=cfg.replay,
        replay_per_batch=cfg.replay_per_batch if cfg.replay is not None else 0,
        negatives=cfg.negatives,
        object_negatives=cfg.object_negatives,
        l2sp=cfg.l2sp,
        negatives_only_scenes=True,
        workers=cfg.workers,
        device=cfg.device,
    )


def finetune(cfg: FinetuneConfig) -> dict[str, object]:
    """Fine-tune, then write ``model.pt`` and ``finetune.json`` into ``cfg.out``."""
    from models.checkpoint import file_sha256, load_model, save_checkpoint
    from models.training.blend import interpolate_weights, squared_distance
    from models.training.loop import train

    scenes = user_scenes(cfg.data, cfg.format)
    base_info, base_sha = load_model(cfg.base)[1], file_sha256(cfg.base)
    of_base = checkpoint_version(cfg.base, base_info, base_sha)
    version = cfg.version or learned_version(of_base, base_sha, scenes)
    base = f"{base_info.name} {of_base} (sha256 {base_sha})"
    t0 = time.perf_counter()
    summary = train(_train_config(cfg))
    if not summary:  # another rank of a torchrun
        return {}
    out = Path(cfg.out)
    model, info, ckpt = load_model(out / "train" / "final.pt")
    base_model = load_model(cfg.base)[0]
    moved = squared_distance(base_model, model)
    if cfg.interpolation < 1.0:
        model.load_state_dict(interpolate_weights(base_model.state_dict(), model.state_dict(), cfg.interpolation))
    # What it trained on, its base's included: a gate must never judge it on any of those frames.
    trained_on = tuple(dict.fromkeys([*base_info.trained_on, *info.trained_on]))
    info = replace(info, version=version, base_model=base, trained_on=trained_on)
    save_checkpoint(out / "model.pt", model, info, step=ckpt["step"], config=ckpt["config"])
    result = {
        "version": version,
        "base_model": base,
        "training_data": info.training_data,
        "scenes": [s.name for s in scenes],
        "steps": cfg.steps,
        "fit": summary["history"][-1]["train_accuracy"],
        "moved": moved,  # squared distance of the trained weights from the base's, before any interpolation
        "seconds": round(time.perf_counter() - t0, 1),
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()},
    }
    (out / "finetune.json").write_text(json.dumps(result, indent=2) + "\n")
    return result
