"""`grasp train`: Adam + smooth L1 on the four heads, counted in optimiser steps, resumable.

The validation parts are carved from the training data with the same grouping as the test
split (whole objects for object-wise; blocks of consecutive scenes for the RGB-only crops), so
the test fold is never looked at until the run ends. Every ``val_every`` steps the run records
its loss, its accuracy on the scenes it trains on (the fit) and on both validation parts, and
writes ``last.pt`` (resumable) and ``history.json`` (for plots while it runs).

Under ``torchrun`` every process trains its share of each batch with DistributedDataParallel
(see :mod:`models.distributed`); rank 0 alone validates and writes files.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from models.batches import BatchRecipe, TrainBatches, worker_init
from models.checkpoint import TorchPredictor, load_model, save_checkpoint
from models.crops import Crop, load_cornell_crops, scene_blocks
from models.datasets import Scene, load_dataset
from models.distributed import join, weights_digest
from models.evaluation import evaluate, evaluate_crops
from models.finetune import FREEZE
from models.modelinfo import ModelInfo
from models.network import parameter_count, rescnn
from models.preprocess import OBJECT_HEIGHT_M, InputSpec, RandomAffine
from models.splits import SplitKind, k_fold, train_validation

__all__ = ["TrainConfig", "train"]

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    data: Path
    out: Path
    format: str = "cornell"
    steps: int = 5000  # optimiser steps in all; the cosine schedule spans them
    batch_size: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    split: SplitKind = "object"
    folds: int = 5
    fold: int | None = None  # None: train on every scene (the shipped model)
    val_fraction: float = 0.15
    val_every: int = 250  # steps between validations (and resumable checkpoints)
    in_channels: int = 4
    support_degree: int | None = None  # of the depth channel's support surface; None: the init's, else 2
    precision: str = "auto"  # auto | fp32 | bf16
    device: str = "auto"
    limit: int | None = None
    workers: int = 1  # data workers making batches while the step computes; 0: in the training process
    resume: bool = False
    augment: RandomAffine = field(default_factory=RandomAffine)
    rgb_dropout: float = 0.0  # share of RGB-D samples whose colour is blanked
    depth_dropout: float = 0.0  # share of RGB-D samples whose depth is shown as missing
    peaked_quality: bool = False  # Gaussian quality targets (see encode_targets); False: flat 1
    ema_decay: float = 0.0  # per-step weight averaging of the model that is validated and kept; 0: off
    width_weight: float = 10.0  # weight of the width head's loss against the other three (see _loss)
    object_negatives: float = 0.0  # weight of a quality term on unlabelled pixels that stand above the support; 0: off
    negatives: float = 0.0  # weight of quality 0 on the centres of rectangles labelled as failing (cneg); 0: off
    paste: float = 0.0  # copy-paste: share of training samples with other training objects laid on their table
    paste_max: int = 2  # at most this many objects laid on one sample
    crops: Path | None = None  # cornell-crops root: RGB-only crops mixed into every batch
    crops_per_batch: int = 0
    crop_val_block: int = 10  # held-out crop scenes: every crop_val_every-th block of this many
    crop_val_every: int = 5
    crop_limit: int | None = None
    init: Path | None = None  # start from this checkpoint's weights (a fine-tune) instead of at random
    freeze: str = "none"  # one of FREEZE
    replay: Path | None = None  # RGB-D dataset root replayed in every batch (against forgetting)
    replay_format: str = "cornell"
    replay_per_batch: int = 0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.lr <= 0 or self.val_every < 1:
            raise ValueError(f"steps, batch size, validation interval and learning rate must be positive: {self}")
        if self.fold is not None and not 0 <= self.fold < self.folds:
            raise ValueError(f"fold {self.fold} is outside 0..{self.folds - 1}")
        if self.width_weight <= 0:
            raise ValueError(f"width_weight must be positive, got {self.width_weight}")
        if self.support_degree is not None:
            InputSpec(support_degree=self.support_degree)  # the input spec's own degree check
        if not 0.0 <= self.paste <= 1.0 or self.paste_max < 1:
            raise ValueError(f"paste must be in [0, 1] and paste_max >= 1, got {self.paste} and {self.paste_max}")
        if self.object_negatives < 0 or self.negatives < 0:
            raise ValueError(
                f"object_negatives and negatives must be >= 0, got {self.object_negatives}, {self.negatives}"
            )
        if self.object_negatives and self.in_channels != 4:
            raise ValueError("object_negatives needs the depth channel (in_channels 4) to tell objects from the table")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"precision must be auto, fp32 or bf16, got {self.precision!r}")
        if not 0 <= self.crops_per_batch <= self.batch_size:
            raise ValueError(f"crops_per_batch must be in 0..{self.batch_size}, got {self.crops_per_batch}")
        if self.crops_per_batch and self.crops is None:
            raise ValueError("crops_per_batch > 0 needs --crops (the cornell-crops root)")
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0, got {self.workers}")
        if self.freeze not in FREEZE:
            raise ValueError(f"freeze must be one of {FREEZE}, got {self.freeze!r}")
        if self.freeze != "none" and self.init is None:
            raise ValueError(f"freeze={self.freeze!r} keeps trained weights fixed: it needs init (a checkpoint)")
        if self.replay_per_batch and self.replay is None:
            raise ValueError("replay_per_batch > 0 needs replay (an RGB-D dataset root)")
        if self.crops_per_batch < self.batch_size <= self.crops_per_batch + self.replay_per_batch:
            raise ValueError(
                f"crops ({self.crops_per_batch}) and replayed scenes ({self.replay_per_batch}) per batch leave "
                f"no room for the training scenes in a batch of {self.batch_size}"
            )

    def to_dict(self) -> dict[str, object]:
        """The recipe as JSON-ready values: written into checkpoints and summaries."""
        paths = {k: None if getattr(self, k) is None else str(getattr(self, k)) for k in ("crops", "init", "replay")}
        d = asdict(replace(self, data=str(self.data), out=str(self.out), **paths))
        d["augment"] = asdict(self.augment)
        return d

    @property
    def recipe(self) -> BatchRecipe:
        return BatchRecipe(
            self.augment, self.rgb_dropout, self.depth_dropout, self.peaked_quality, self.paste, self.paste_max
        )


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


def _loss(
    pred: tuple[torch.Tensor, ...],
    y: torch.Tensor,
    width_weight: float = 1.0,
    standing: torch.Tensor | None = None,
    object_negatives: float = 0.0,
    negatives: float = 0.0,
) -> torch.Tensor:
    """Smooth L1 per head, balanced between grasp pixels and the rest.

    ~99 % of target pixels are "no grasp". Averaged over the whole map, quality learns to be 0
    everywhere and angle/width learn a constant long before they learn the objects; so quality
    weighs grasp and background pixels equally, and angle and width are judged only where a grasp
    is marked (the only pixels decoding reads them at).

    Width targets (opening / 100 px) spread by only ~0.08 around 0.2, so in smooth L1's quadratic
    range their gradient is a tenth of the other heads': with weight 1 the trained width head is
    nearly constant (std 0.027 against the targets' 0.084, correlation 0.3 even on training
    pixels). ``width_weight`` scales that term back up.

    Averaged over every background pixel, a false grasp on an object is nearly free: a hair
    brush's bristle head is ~300 of ~50,000 background pixels, so the trained network keeps
    quality 1.0 there although no label covers it, and the top-1 grasp lands on it.
    ``object_negatives`` adds a term averaged over the unlabelled pixels that ``standing`` marks
    (height above the support from the input's depth channel), which weighs those pixels as much
    as the whole empty table. ``negatives`` does the same on the centres of rectangles labelled
    as failing grasps (Cornell's ``cneg``, an operator's "bad" mark), where no positive covers them.
    """
    q, cos2, sin2, width = (p[:, 0].float() for p in pred)
    mask = y[:, 0] > 0
    background = F.smooth_l1_loss(q[~mask], y[:, 0][~mask])
    if not mask.any():
        return background
    heads = ((0, q, 1.0), (1, cos2, 1.0), (2, sin2, 1.0), (3, width, width_weight))
    loss = background + sum(w * F.smooth_l1_loss(p[mask], y[:, i][mask]) for i, p, w in heads)
    if object_negatives and standing is not None:
        unlabelled = standing & ~mask
        if unlabelled.any():
            loss = loss + object_negatives * F.smooth_l1_loss(q[unlabelled], y[:, 0][unlabelled])
    failing = (y[:, 4] > 0) & ~mask if negatives and y.shape[1] > 4 else None
    if failing is not None and failing.any():
        loss = loss + negatives * F.smooth_l1_loss(q[failing], torch.zeros_like(q[failing]))
    return loss


@dataclass
class _State:
    step: int = 0
    best_score: float = -1.0
    best_step: int = -1
    history: list[dict] = field(default_factory=list)


@dataclass
class _Data:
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


def _load(cfg: TrainConfig) -> _Data:
    scenes = load_dataset(cfg.data, cfg.format, cfg.limit)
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
    return _Data(scenes, train_idx, val_idx, test, crops, val_crops, replay)


def _first_crop_per_scene(crops: list[Crop]) -> list[Crop]:
    """One crop of each held-out scene: the periodic check; all of them are scored at the end."""
    seen: dict[str, Crop] = {}
    for c in crops:
        seen.setdefault(c.scene, c)
    return list(seen.values())


def _validate(predictor: TorchPredictor, data: _Data, crops: list[Crop]) -> dict[str, float]:
    """Fit on the training scenes, and accuracy on both validation parts, as JSON-ready values."""
    record = {"train_accuracy": evaluate(predictor, data.train_scenes).accuracy}
    if data.val:
        record["val_accuracy"] = evaluate(predictor, data.val_scenes).accuracy
    if crops:
        record["crop_val_accuracy"] = evaluate_crops(predictor, crops).accuracy
    return record


def _score(record: dict[str, float]) -> float:
    """Checkpoints are kept on the mean of the validation accuracies there are (unseen objects only).

    With no validation part at all, the latest checkpoint is the model.
    """
    parts = [record[k] for k in ("val_accuracy", "crop_val_accuracy") if k in record]
    return float(np.mean(parts)) if parts else float(record["step"])


def _resume(
    last: Path, device: str, model: torch.nn.Module, opt, sched, ema: AveragedModel, cfg: TrainConfig
) -> _State:
    """Load ``last.pt``; a checkpoint from before step counting cannot continue and says why."""
    _, _, ckpt = load_model(last, device)
    state = ckpt.get("state", {})
    if "step" not in state:
        raise ValueError(
            f"{last} was written by the epoch-based trainer (before 1.2.0): its schedule cannot be continued "
            "in steps; start a new run directory"
        )
    stored = ckpt.get("config", {}).get("steps")
    if stored is not None and stored != cfg.steps:
        raise ValueError(f"{last} was trained for {stored} steps; resume it with --steps {stored}")
    model.load_state_dict(ckpt["model"])
    opt.load_state_dict(ckpt["optimizer"])
    sched.load_state_dict(ckpt["scheduler"])
    if "torch_rng" in ckpt:  # dropout masks: a resumed run draws the ones an uninterrupted run would
        torch.set_rng_state(ckpt["torch_rng"].cpu())
    if "ema" in ckpt:
        ema.load_state_dict(ckpt["ema"])
    else:
        log.warning("%s has no weight average; it restarts from the current weights", last)
        ema.module.load_state_dict(model.state_dict())
    log.info("resumed %s at step %d", last, state["step"])
    return _State(**state)


def _loader(batches: TrainBatches, start: int, workers: int) -> torch.utils.data.DataLoader:
    """Batches from ``start`` on, made by ``workers`` spawned processes.

    Spawned, not forked: a forked child inherits OpenCV's and OpenMP's thread pools mid-state
    and hangs on its first call into them (seen here: ``cv2.setNumThreads`` never returned).
    The data travel to the worker once, pickled, when the loader starts.
    """
    return torch.utils.data.DataLoader(
        batches,
        batch_size=None,
        sampler=range(start, len(batches)),
        num_workers=workers,
        worker_init_fn=worker_init if workers else None,
        prefetch_factor=4 if workers else None,
        multiprocessing_context="spawn" if workers else None,
        # Its own generator: drawing the loader's base seed from the global one would shift the
        # dropout masks of a resumed run against an uninterrupted one.
        generator=torch.Generator().manual_seed(0),
    )


def _start(cfg: TrainConfig, data: _Data, device: str) -> tuple[torch.nn.Module, ModelInfo]:
    """A fresh network, or the ``init`` checkpoint's weights and info (a fine-tune keeps its base's
    input spec and jaw size: they describe the camera view and the gripper, not the new scenes).

    Only the support surface's degree may be changed from the base's, on request: the weights then
    learn the new depth normalisation from where they are (a cheap probe of an input change).
    """
    # channels_last lets oneDNN pick its fast convolution kernels: ~2x faster training on CPU.
    model = rescnn(in_channels=cfg.in_channels).to(device, memory_format=torch.channels_last)
    if cfg.init is None:
        spec = InputSpec(in_channels=cfg.in_channels, support_degree=cfg.support_degree or InputSpec.support_degree)
        return model, ModelInfo(spec=spec, jaw_fraction=_jaw_fraction(data.train_scenes))
    base, info, _ = load_model(cfg.init, device)
    if (info.spec.in_channels, cfg.in_channels) == (3, 4):
        return _from_colour(model, base, cfg, data)
    if info.spec.in_channels != cfg.in_channels:
        raise ValueError(
            f"{cfg.init} takes {info.spec.in_channels} input channels, this run was asked for {cfg.in_channels}"
        )
    spec = info.spec if cfg.support_degree is None else replace(info.spec, support_degree=cfg.support_degree)
    if spec != info.spec:
        log.info(
            "%s was trained on a degree-%d support surface; this run uses degree %d",
            cfg.init,
            info.spec.support_degree,
            spec.support_degree,
        )
    model.load_state_dict(base.state_dict())
    _freeze(model, cfg.freeze)
    return model, replace(info, spec=spec)


def _from_colour(
    model: torch.nn.Module, base: torch.nn.Module, cfg: TrainConfig, data: _Data
) -> tuple[torch.nn.Module, ModelInfo]:
    """An RGB-D network started from an RGB one (pretrained on the RGB-only crops): every weight
    copied, the first layer's depth filters at zero, so its first step computes what the RGB
    network computed and the depth channel is learnt from there. The input spec is a new RGB-D
    one (the RGB network had no depth to normalise); the jaw size comes from these scenes."""
    weights = base.state_dict()
    first = "encoder.0.0.weight"
    colour = weights[first]
    weights[first] = torch.cat([colour, torch.zeros_like(colour[:, :1])], dim=1)
    model.load_state_dict(weights)
    _freeze(model, cfg.freeze)
    spec = InputSpec(in_channels=4, support_degree=cfg.support_degree or InputSpec.support_degree)
    log.info("%s is an RGB network: its weights start the RGB-D one, depth filters at zero", cfg.init)
    return model, ModelInfo(spec=spec, jaw_fraction=_jaw_fraction(data.train_scenes))


def _freeze(model: torch.nn.Module, what: str) -> None:
    """``encoder``: only the decoder and heads learn; ``bn``: BatchNorm keeps the base's statistics.

    A handful of scenes repeated for hundreds of steps is a poor sample of the world: BatchNorm
    statistics re-estimated on it drift toward those scenes, and an encoder trained on it forgets
    the features the base learned from every other object.
    """
    if what == "encoder":
        model.encoder.requires_grad_(False)
    if what in ("bn", "encoder"):
        for m in _batchnorms(model):
            m.requires_grad_(False)


def _batchnorms(model: torch.nn.Module) -> list[torch.nn.Module]:
    return [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]


def _train_mode(model: torch.nn.Module, freeze: str) -> None:
    """Train mode, except that frozen BatchNorm layers keep normalising with the base's statistics."""
    model.train()
    if freeze == "none":
        return
    for m in _batchnorms(model):
        m.eval()
    if freeze == "encoder":
        model.encoder.eval()


def _training_data(cfg: TrainConfig, data: _Data) -> str:
    text = f"{cfg.format}:{Path(cfg.data).name} ({len(data.train)} scenes"
    text += f", {cfg.split}-wise fold {cfg.fold}/{cfg.folds}" if cfg.fold is not None else ""
    text += f"; cornell-crops: {len(data.crops)} RGB-only crops" if cfg.crops_per_batch else ""
    text += f"; replayed {cfg.replay_format}:{Path(cfg.replay).name} ({len(data.replay)} scenes)" if data.replay else ""
    return text + ")"


def train(cfg: TrainConfig) -> dict[str, object]:
    """Train one model; returns a summary (on rank 0; other ranks of a ``torchrun`` get ``{}``).

    Writes ``best.pt`` (best validation score), ``final.pt`` (the last step), ``last.pt`` (with
    optimiser state, for ``--resume``), ``history.json`` and ``summary.json``.
    """
    ranks, device = join(_device(cfg.device))
    bf16 = _use_bf16(cfg.precision, device)
    torch.manual_seed(cfg.seed)
    data = _load(cfg)
    model, info = _start(cfg, data, device)
    info = replace(info, training_data=_training_data(cfg, data))
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.steps, eta_min=cfg.lr * 0.02)
    ema = _averaged(model, cfg.ema_decay)
    out = Path(cfg.out)
    last = out / "last.pt"
    state = _resume(last, device, model, opt, sched, ema, cfg) if cfg.resume and last.exists() else _State()
    net = model
    if ranks.distributed:
        net = DistributedDataParallel(model, device_ids=[ranks.local_rank] if device.startswith("cuda") else None)
    if ranks.lead:
        log.info(
            "Res-CNN %s parameters; %d train / %d validation / %d test scenes; %d train / %d validation crops; "
            "%d replayed scenes; %s%s; %d rank(s)",
            f"{parameter_count(model):,}",
            len(data.train),
            len(data.val),
            len(data.test),
            len(data.crops) if cfg.crops_per_batch else 0,
            len(data.val_crops),
            len(data.replay),
            device,
            " bf16" if bf16 else "",
            ranks.world,
        )
    batches = TrainBatches(
        data.train_scenes,
        data.crops,
        info.spec,
        cfg.recipe,
        batch_size=cfg.batch_size,
        crops_per_batch=cfg.crops_per_batch,
        steps=cfg.steps,
        seed=cfg.seed,
        replay=data.replay,
        replay_per_batch=cfg.replay_per_batch,
        rank=ranks.rank,
        world=ranks.world,
    )
    check_crops = _first_crop_per_scene(data.val_crops)
    bar = tqdm(total=cfg.steps, initial=state.step, desc="train", unit="step", mininterval=10, disable=not ranks.lead)
    losses: list[float] = []
    t0 = time.perf_counter()
    _train_mode(model, cfg.freeze)
    for step, (x, y) in enumerate(_loader(batches, state.step, cfg.workers), start=state.step + 1):
        x = x.to(device, memory_format=torch.channels_last)
        y = y.to(device)
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=bf16):
            pred = net(x)
        standing = x[:, -1] > OBJECT_HEIGHT_M / info.spec.depth_range_m if cfg.object_negatives else None
        loss = _loss(pred, y, cfg.width_weight, standing, cfg.object_negatives, cfg.negatives)
        loss.backward()
        opt.step()
        sched.step()
        ema.update_parameters(model)
        losses.append(loss.item())
        bar.update(1)
        if step % cfg.val_every and step != cfg.steps:
            continue
        record: dict = {"step": step, "loss": float(np.mean(losses)), "lr": sched.get_last_lr()[0]}
        record["samples_per_s"] = len(losses) * cfg.batch_size / (time.perf_counter() - t0)
        if ranks.distributed:
            digests = ranks.gather(weights_digest(model))
            if len(set(digests)) > 1:
                raise RuntimeError(f"step {step}: the ranks' weights have drifted apart: {digests}")
            if ranks.lead:
                record["ranks"] = ranks.world
                record["weights_sha256"] = digests  # one per rank, all equal (checked above)
        state.step = step
        if ranks.lead:
            record |= _validate(TorchPredictor(ema.module, info, device), data, check_crops)
            state.history.append(record)
            _keep(cfg, out, state, record, model, ema, opt, sched, info)
            bar.set_postfix({k: f"{v:.3f}" for k, v in record.items() if k.endswith(("loss", "accuracy"))})
            log.info("step %d: %s", step, json.dumps({k: _rounded(v) for k, v in record.items()}))
        ranks.barrier()  # the others wait while rank 0 validates and writes
        _train_mode(model, cfg.freeze)
        losses, t0 = [], time.perf_counter()
    bar.close()
    if not ranks.lead:
        return {}
    if state.step == cfg.steps:  # the end of the schedule, without optimiser state: what ships
        save_checkpoint(out / "final.pt", ema.module, info, step=state.step, config=cfg.to_dict())
    return _summarise(cfg, data, state, out, device, parameter_count(model))


def _rounded(v: object) -> object:
    return round(v, 4) if isinstance(v, float) else v


def _keep(
    cfg: TrainConfig,
    out: Path,
    state: _State,
    record: dict,
    model: torch.nn.Module,
    ema: AveragedModel,
    opt,
    sched,
    info: ModelInfo,
) -> None:
    """Rank 0's files after a validation: ``best.pt`` when it scores best, ``last.pt``, ``history.json``."""
    score = _score(record)
    if score >= state.best_score:
        state.best_score, state.best_step = score, record["step"]
        save_checkpoint(out / "best.pt", ema.module, info, step=record["step"], config=cfg.to_dict())
    save_checkpoint(
        out / "last.pt",
        model,
        info,
        ema=ema.state_dict(),
        optimizer=opt.state_dict(),
        scheduler=sched.state_dict(),
        state=asdict(state),
        config=cfg.to_dict(),
        torch_rng=torch.get_rng_state(),
    )
    (out / "history.json").write_text(json.dumps(state.history, indent=1) + "\n")


def _summarise(
    cfg: TrainConfig, data: _Data, state: _State, out: Path, device: str, parameters: int
) -> dict[str, object]:
    """The run's record, with the kept checkpoint scored on every held-out crop and the test fold."""
    summary: dict[str, object] = {
        "config": cfg.to_dict(),
        "parameters": parameters,
        "best_step": state.best_step,
        "train_scenes": [data.scenes[i].name for i in data.train],
        "val_scenes": [data.scenes[i].name for i in data.val],
        "test_scenes": [data.scenes[i].name for i in data.test],
        "train_crops": len(data.crops) if cfg.crops_per_batch else 0,
        "val_crop_scenes": sorted({c.scene for c in data.val_crops}),
        "train_seconds": sum(r["step_seconds"] for r in _timed(state.history, cfg.batch_size)),
        "history": state.history,
    }
    best = TorchPredictor.from_checkpoint(out / "best.pt", device)
    if data.val_crops:
        result = evaluate_crops(best, data.val_crops)
        summary["crop_val"] = {"n": result.n, "correct": result.correct, "accuracy": result.accuracy}
    if data.test:
        result = evaluate(best, [data.scenes[i] for i in data.test])
        summary["test"] = {
            "n": result.n,
            "correct": result.correct,
            "accuracy": result.accuracy,
            "failed": result.summary()["failed"],
        }
        log.info("test fold %s: %d/%d = %.1f %%", cfg.fold, result.correct, result.n, 100 * result.accuracy)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _timed(history: list[dict], batch_size: int) -> list[dict]:
    """Seconds each recorded interval took (steps since the last record / its samples per second)."""
    out, previous = [], 0
    for r in history:
        out.append({"step_seconds": (r["step"] - previous) * batch_size / r["samples_per_s"]})
        previous = r["step"]
    return out


def _averaged(model: torch.nn.Module, decay: float) -> AveragedModel:
    """An exponential moving average of the weights and BatchNorm statistics.

    With ~60 training scenes in batches of 8, validation accuracy of the raw weights swings by
    30-50 points between neighbouring epochs; with averaging on, the average is what gets validated
    and kept, so the kept checkpoint does not depend on which side of a swing the last step landed.
    ``decay`` 0 (the shipped recipe) makes the average the current weights.
    """
    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)
