"""`grasp finetune`: the shipped model adapted to a user's own labelled scenes, in minutes on a CPU.

A fine-tune is a short training run (:func:`models.training.train`) that starts from a
checkpoint, keeps its input spec and jaw size, trains on every scene in the user's folder (there
is no validation part: with one or two scenes there is nothing to spare), and then writes what the
service loads: ``RUN/model.pt`` and ``RUN/model.onnx``, whose metadata name the base model, the
fine-tune's own version and the data it saw. The defaults are the recipe measured in
``benchmarks/few_shot.py`` (see the model card).
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from models.datasets import DEFAULT_CORNELL_ROOT, LAYOUTS, Scene, load_with_report

if TYPE_CHECKING:
    from models.modelinfo import ModelInfo
    from models.training import TrainConfig

__all__ = ["DEFAULT_BASE", "FREEZE", "FinetuneConfig", "base_version", "finetune", "user_scenes"]

DEFAULT_BASE = Path(__file__).resolve().parent / "weights" / "rescnn-cornell.pt"
# What a run starting from a checkpoint keeps fixed (models.training._freeze). Kept here, free of
# torch, because the `grasp` parser offers them and `grasp serve` must not import torch.
FREEZE = ("none", "bn", "encoder")


@dataclass(frozen=True)
class FinetuneConfig:
    data: Path
    out: Path
    format: str = "cornell"
    base: Path = DEFAULT_BASE
    steps: int = 600  # benchmarks/teach.py: 150 steps tuned 21 -> 22 of 23 unseen scenes, 600 -> 23 (model card)
    batch_size: int = 8
    lr: float = 2e-4
    freeze: str = "bn"  # see models.training._freeze
    replay: Path | None = DEFAULT_CORNELL_ROOT  # the base's training scenes, mixed in against forgetting
    replay_per_batch: int = 4
    negatives: float = 1.0  # weight of quality 0 on the rectangles marked as failing (cneg, the page's "bad")
    object_negatives: float = 10.0  # quality 0 on unlabelled pixels standing on the table, as the base learnt it
    version: str | None = None  # default: BASE_VERSION+ft.FOLDER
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
        if self.negatives < 0 or self.object_negatives < 0:
            raise ValueError(f"negative weights must be >= 0, got {self.negatives} and {self.object_negatives}")
        if self.replay is not None and not Path(self.replay).is_dir():
            raise FileNotFoundError(
                f"replay data {self.replay} does not exist: point --replay at the base model's training "
                "scenes (Cornell layout), or pass --no-replay"
            )


def user_scenes(root: Path, fmt: str) -> list[Scene]:
    """Every scene of the user's folder, or an error that says what is wrong with it.

    Stricter than the dataset loaders, which skip and report bad scenes: with a handful of frames
    each one matters, so one that cannot be read stops the run instead of silently going missing.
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
    scenes, report = load_with_report(root, fmt)
    if report.skipped_scenes:
        raise ValueError(
            f"--data {root}: {len(report.skipped_scenes)} of {len(report.skipped_scenes) + len(scenes)} scenes "
            f"cannot be used; fix or remove them: {report.skipped_scenes}"
        )
    return scenes


def _slug(text: str) -> str:
    return re.sub(r"[^0-9A-Za-z-]+", "-", text).strip("-") or "data"


def base_version(base: Path, info: ModelInfo, sha256: str) -> str:
    """The version of checkpoint ``base`` (its ``info`` and ``sha256`` already read); a ``.pt``
    written before versions were stored in it takes the version of the ONNX file beside it, if that
    file says it was exported from this very checkpoint."""
    if info.version != "0.0.0":
        return info.version
    from export.onnx_export import read_metadata

    onnx = Path(base).with_suffix(".onnx")
    props = read_metadata(onnx) if onnx.exists() else {}
    return props.get("version", "0.0.0") if props.get("checkpoint_sha256") == sha256 else "0.0.0"


def _train_config(cfg: FinetuneConfig) -> TrainConfig:
    from models.training import TrainConfig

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
        workers=cfg.workers,
        device=cfg.device,
    )


def finetune(cfg: FinetuneConfig) -> dict[str, object]:
    """Fine-tune, then write ``model.pt``, ``model.onnx`` and ``finetune.json`` into ``cfg.out``."""
    from export.onnx_export import export_model
    from models.checkpoint import file_sha256, load_model, save_checkpoint
    from models.training import train

    scenes = user_scenes(cfg.data, cfg.format)
    base_info, base_sha = load_model(cfg.base)[1], file_sha256(cfg.base)
    of_base = base_version(cfg.base, base_info, base_sha)
    version = cfg.version or f"{of_base}+ft.{_slug(Path(cfg.data).resolve().name)}"
    base = f"{base_info.name} {of_base} (sha256 {base_sha})"
    t0 = time.perf_counter()
    summary = train(_train_config(cfg))
    if not summary:  # another rank of a torchrun
        return {}
    out = Path(cfg.out)
    model, info, ckpt = load_model(out / "train" / "final.pt")
    info = replace(info, version=version, base_model=base)
    save_checkpoint(out / "model.pt", model, info, step=ckpt["step"], config=ckpt["config"])
    export_model(model, replace(info, checkpoint_sha256=file_sha256(out / "model.pt")), out / "model.onnx")
    result = {
        "version": version,
        "base_model": base,
        "training_data": info.training_data,
        "scenes": [s.name for s in scenes],
        "steps": cfg.steps,
        "fit": summary["history"][-1]["train_accuracy"],
        "seconds": round(time.perf_counter() - t0, 1),
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()},
    }
    (out / "finetune.json").write_text(json.dumps(result, indent=2) + "\n")
    return result
