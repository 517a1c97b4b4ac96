"""What a run reads, split once: RGB-D train/validation/test scenes, crop parts, replayed scenes.

The validation parts are carved from the training data with the same grouping as the test split
(whole objects for object-wise; blocks of consecutive scenes for the RGB-only crops), so the test
fold is never looked at until the run ends.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from models.crops import Crop, load_cornell_crops, scene_blocks
from models.datasets import Scene, load_dataset
from models.splits import k_fold, train_validation
from models.training.config import TrainConfig

__all__ = ["TrainingData", "describe_data", "first_crop_per_scene", "load_data"]


@dataclass
class TrainingData:
    """Everything a run reads, split once: RGB-D train/validation/test scenes and crop parts."""

    scenes: list[Scene]
    train: list[int]
    val: list[int]
    test: list[int]
    crops: list[Crop]
    val_crops: list[Crop]
    replay: list[Scene] = field(default_factory=list)

    @property
    def train_scenes(self) -> list[Scene]:
        return [self.scenes[i] for i in self.train]

    @property
    def val_scenes(self) -> list[Scene]:
        return [self.scenes[i] for i in self.val]


def load_data(cfg: TrainConfig) -> TrainingData:
    scenes = load_dataset(cfg.data, cfg.format, cfg.limit, cfg.negatives_only_scenes)
    if cfg.fold is None:
        pool, test = list(range(len(scenes))), []
    else:
        fold = k_fold(scenes, cfg.split, cfg.folds, cfg.seed)[cfg.fold]
        pool, test = list(fold.train), list(fold.test)
    train_idx, val_idx = train_validation(scenes, pool, cfg.split, cfg.val_fraction, cfg.seed)
    crops: list[Crop] = []
    val_crops: list[Crop] = []
    if cfg.crops is not None:
        everything, _ = load_cornell_crops(cfg.crops, limit=cfg.crop_limit)
        held = scene_blocks([c.scene for c in everything], cfg.crop_val_block, cfg.crop_val_every)
        crops = [c for c in everything if c.scene not in held]
        val_crops = [c for c in everything if c.scene in held]
    replay = load_dataset(cfg.replay, cfg.replay_format) if cfg.replay is not None and cfg.replay_per_batch else []
    return TrainingData(scenes, train_idx, val_idx, test, crops, val_crops, replay)


def first_crop_per_scene(crops: list[Crop]) -> list[Crop]:
    """One crop of each held-out scene: the periodic check; all of them are scored at the end."""
    seen: dict[str, Crop] = {}
    for c in crops:
        seen.setdefault(c.scene, c)
    return list(seen.values())


def describe_data(cfg: TrainConfig, data: TrainingData) -> str:
    text = f"{cfg.format}:{Path(cfg.data).name} ({len(data.train)} scenes"
    text += f", {cfg.split}-wise fold {cfg.fold}/{cfg.folds}" if cfg.fold is not None else ""
    text += f"; cornell-crops: {len(data.crops)} RGB-only crops" if cfg.crops_per_batch else ""
    text += f"; replayed {cfg.replay_format}:{Path(cfg.replay).name} ({len(data.replay)} scenes)" if data.replay else ""
    return text + ")"
