"""`grasp train`: Adam + smooth L1 on the four heads, seeded, resumable, best-on-validation.

The validation part is carved from the training scenes with the same grouping as the test split
(whole objects for object-wise), so the test fold is never looked at until the run ends.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from models.checkpoint import TorchPredictor, load_model, save_checkpoint
from models.datasets import Scene, load_dataset
from models.evaluation import evaluate
from models.geometry import encode_targets, transform_grasps
from models.modelinfo import ModelInfo
from models.network import parameter_count, rescnn
from models.preprocess import InputSpec, RandomAffine, prepare, view_matrix
from models.splits import SplitKind, k_fold, train_validation

__all__ = ["TrainConfig", "train"]

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    data: Path
    out: Path
    format: str = "cornell"
    epochs: int = 150
    batch_size: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    split: SplitKind = "object"
    folds: int = 5
    fold: int | None = None  # None: train on every scene (the shipped model)
    val_fraction: float = 0.15
    val_every: int = 5
    in_channels: int = 4
    precision: str = "auto"  # auto | fp32 | bf16
    device: str = "auto"
    limit: int | None = None
    max_steps: int | None = None  # per epoch; for smoke runs
    resume: bool = False
    augment: RandomAffine = field(default_factory=RandomAffine)
    rgb_dropout: float = 0.0  # share of training samples whose colour is blanked
    peaked_quality: bool = False  # Gaussian quality targets (see encode_targets); False: flat 1
    ema_decay: float = 0.0  # per-step weight averaging of the model that is validated and kept; 0: off
    width_weight: float = 1.0  # weight of the width head's loss against the other three (see _loss)

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError(f"epochs, batch size and learning rate must be positive: {self}")
        if self.fold is not None and not 0 <= self.fold < self.folds:
            raise ValueError(f"fold {self.fold} is outside 0..{self.folds - 1}")
        if self.width_weight <= 0:
            raise ValueError(f"width_weight must be positive, got {self.width_weight}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"precision must be auto, fp32 or bf16, got {self.precision!r}")

    def to_dict(self) -> dict[str, object]:
        """The recipe as JSON-ready values: written into checkpoints and summaries."""
        d = asdict(replace(self, data=str(self.data), out=str(self.out)))
        d["augment"] = asdict(self.augment)
        return d


def _device(name: str) -> str:
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def _use_bf16(precision: str, device: str) -> bool:
    """bf16 autocast where the hardware has it (AMX/AVX512-BF16 CPUs, CUDA): ~3x faster here."""
    if precision != "auto":
        return precision == "bf16"
    if device == "cuda":
        return torch.cuda.is_bf16_supported()
    return torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()


def _jaw_fraction(scenes: list[Scene]) -> float:
    return float(np.median([g.jaw_size / min(s.depth.shape) for s in scenes for g in s.grasps]))


def _sample(
    scene: Scene,
    spec: InputSpec,
    augment: RandomAffine | None,
    rng: np.random.Generator,
    rgb_dropout: float = 0.0,
    peaked: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """One (input, targets) pair; image and rectangles go through the same matrix.

    Photometric augmentation jitters each colour channel's contrast, and ``rgb_dropout`` blanks
    the colour of some samples altogether (zero is the view's mean colour after normalisation):
    new objects share shape with the training ones far more than colour, so the network is
    pushed to read the height map too.
    """
    m = view_matrix(scene.depth.shape, spec.size)
    if augment is not None:
        m = augment(m, spec.size, rng)
    prepared = prepare(scene.rgb, scene.depth, spec, m)
    x = prepared.tensor
    if augment is not None and spec.in_channels != 1:
        x[:3] *= rng.uniform(0.7, 1.3, size=(3, 1, 1)).astype(np.float32)
        if spec.in_channels == 4 and rng.random() < rgb_dropout:
            x[:3] = 0.0
    targets = np.stack(encode_targets(transform_grasps(scene.grasps, m), spec.size, spec.width_scale, peaked=peaked))
    return x, targets


def _loss(pred: tuple[torch.Tensor, ...], y: torch.Tensor, width_weight: float = 1.0) -> torch.Tensor:
    """Smooth L1 per head, balanced between grasp pixels and the rest.

    ~99 % of target pixels are "no grasp". Averaged over the whole map, quality learns to be 0
    everywhere and angle/width learn a constant long before they learn the objects; so quality
    weighs grasp and background pixels equally, and angle and width are judged only where a grasp
    is marked (the only pixels decoding reads them at).

    Width targets (opening / 100 px) spread by only ~0.08 around 0.2, so in smooth L1's quadratic
    range their gradient is a tenth of the other heads': with weight 1 the trained width head is
    nearly constant (std 0.027 against the targets' 0.084, correlation 0.3 even on training
    pixels). ``width_weight`` scales that term back up.
    """
    q, cos2, sin2, width = (p[:, 0].float() for p in pred)
    mask = y[:, 0] > 0
    background = F.smooth_l1_loss(q[~mask], y[:, 0][~mask])
    if not mask.any():
        return background
    heads = ((0, q, 1.0), (1, cos2, 1.0), (2, sin2, 1.0), (3, width, width_weight))
    return background + sum(w * F.smooth_l1_loss(p[mask], y[:, i][mask]) for i, p, w in heads)


@dataclass
class _State:
    epoch: int = 0
    best_score: tuple[float, float] = (-1.0, -math.inf)
    best_epoch: int = -1
    history: list[dict] = field(default_factory=list)


def _split(cfg: TrainConfig, scenes: list[Scene]) -> tuple[list[int], list[int], list[int]]:
    if cfg.fold is None:
        pool, test = list(range(len(scenes))), []
    else:
        fold = k_fold(scenes, cfg.split, cfg.folds, cfg.seed)[cfg.fold]
        pool, test = list(fold.train), list(fold.test)
    train_idx, val_idx = train_validation(scenes, pool, cfg.split, cfg.val_fraction, cfg.seed)
    return train_idx, val_idx, test


def train(cfg: TrainConfig) -> dict[str, object]:
    """Train one model; returns a summary (and writes ``best.pt``, ``last.pt``, ``summary.json``)."""
    device = _device(cfg.device)
    bf16 = _use_bf16(cfg.precision, device)
    torch.manual_seed(cfg.seed)
    scenes = load_dataset(cfg.data, cfg.format, cfg.limit)
    train_idx, val_idx, test_idx = _split(cfg, scenes)
    train_scenes = [scenes[i] for i in train_idx]
    spec = InputSpec(in_channels=cfg.in_channels)
    info = ModelInfo(
        spec=spec,
        jaw_fraction=_jaw_fraction(train_scenes),
        training_data=f"{cfg.format}:{Path(cfg.data).name} ({len(train_idx)} scenes"
        + (f", {cfg.split}-wise fold {cfg.fold}/{cfg.folds})" if cfg.fold is not None else ")"),
    )
    # channels_last lets oneDNN pick its fast convolution kernels: ~2x faster training on CPU.
    model = rescnn(in_channels=cfg.in_channels).to(device, memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs, eta_min=cfg.lr * 0.02)
    ema = _averaged(model, cfg.ema_decay)
    state = _State()
    out = Path(cfg.out)
    last = out / "last.pt"
    if cfg.resume and last.exists():
        _, _, ckpt = load_model(last, device)
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        ema.load_state_dict(ckpt["ema"])
        state = _State(**ckpt["state"])
        log.info("resumed %s at epoch %d", last, state.epoch)
    log.info(
        "Res-CNN %s parameters; %d train / %d validation / %d test scenes; %s%s",
        f"{parameter_count(model):,}",
        len(train_idx),
        len(val_idx),
        len(test_idx),
        device,
        " bf16" if bf16 else "",
    )
    val_scenes = [scenes[i] for i in val_idx]
    bar = tqdm(range(state.epoch, cfg.epochs), desc="train", unit="epoch", initial=state.epoch, total=cfg.epochs)
    for epoch in bar:
        t0 = time.perf_counter()
        model.train()
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(len(train_scenes))
        steps = range(0, len(order), cfg.batch_size)
        if cfg.max_steps is not None:
            steps = steps[: cfg.max_steps]
        losses = []
        for start in steps:
            batch = order[start : start + cfg.batch_size]
            pairs = [
                _sample(train_scenes[i], spec, cfg.augment, rng, cfg.rgb_dropout, cfg.peaked_quality) for i in batch
            ]
            x = torch.from_numpy(np.stack([p[0] for p in pairs])).to(device, memory_format=torch.channels_last)
            y = torch.from_numpy(np.stack([p[1] for p in pairs])).to(device)
            opt.zero_grad(set_to_none=True)
            with torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=bf16):
                pred = model(x)
            loss = _loss(pred, y, cfg.width_weight)
            loss.backward()
            opt.step()
            ema.update_parameters(model)
            losses.append(loss.item())
        sched.step()
        record = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "lr": sched.get_last_lr()[0]}
        if val_scenes and ((epoch + 1) % cfg.val_every == 0 or epoch + 1 == cfg.epochs):
            result = evaluate(TorchPredictor(ema.module, info, device), val_scenes)
            record["val_accuracy"] = result.accuracy
            score = (result.accuracy, -record["loss"])
        elif not val_scenes:
            score = (0.0, float(epoch))  # no validation part: the last epoch is the model
        else:
            score = (-math.inf, 0.0)  # not validated this epoch: never the best
        record["seconds"] = time.perf_counter() - t0
        state.history.append(record)
        state.epoch = epoch + 1
        if score >= state.best_score:
            state.best_score, state.best_epoch = score, epoch + 1
            save_checkpoint(out / "best.pt", ema.module, info, epoch=epoch + 1, config=cfg.to_dict())
        save_checkpoint(
            last,
            model,
            info,
            ema=ema.state_dict(),
            optimizer=opt.state_dict(),
            scheduler=sched.state_dict(),
            state=asdict(state),
            config=cfg.to_dict(),
        )
        bar.set_postfix(loss=f"{record['loss']:.4f}", val=f"{record.get('val_accuracy', float('nan')):.3f}")
    summary: dict[str, object] = {
        "config": cfg.to_dict(),
        "parameters": parameter_count(model),
        "best_epoch": state.best_epoch,
        "train_scenes": [scenes[i].name for i in train_idx],
        "val_scenes": [s.name for s in val_scenes],
        "test_scenes": [scenes[i].name for i in test_idx],
        "train_seconds": sum(r["seconds"] for r in state.history),
        "history": state.history,
    }
    if test_idx:
        best = TorchPredictor.from_checkpoint(out / "best.pt", device)
        result = evaluate(best, [scenes[i] for i in test_idx])
        summary["test"] = {
            "n": result.n,
            "correct": result.correct,
            "accuracy": result.accuracy,
            "failed": result.summary()["failed"],
        }
        log.info("test fold %s: %d/%d = %.1f %%", cfg.fold, result.correct, result.n, 100 * result.accuracy)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _averaged(model: torch.nn.Module, decay: float) -> AveragedModel:
    """An exponential moving average of the weights and BatchNorm statistics.

    With ~60 training scenes in batches of 8, validation accuracy of the raw weights swings by
    30-50 points between neighbouring epochs; with averaging on, the average is what gets validated
    and kept, so the kept checkpoint does not depend on which side of a swing the last step landed.
    ``decay`` 0 (the shipped recipe) makes the average the current weights.
    """
    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)
