"""How a run's network starts: fresh, from a checkpoint (a fine-tune), or from an RGB network; what stays frozen."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import torch

from models.checkpoint import load_model
from models.datasets import Scene
from models.modelinfo import ModelInfo
from models.network import rescnn
from models.preprocess import InputSpec
from models.training.config import TrainConfig
from models.training.data import TrainingData

__all__ = ["batchnorms", "freeze", "from_colour", "jaw_fraction", "start", "train_mode"]

log = logging.getLogger(__name__)


def jaw_fraction(scenes: list[Scene]) -> float:
    return float(np.median([g.jaw_size / min(s.depth.shape) for s in scenes for g in s.grasps]))


def start(cfg: TrainConfig, data: TrainingData, device: str) -> tuple[torch.nn.Module, ModelInfo]:
    """A fresh network, or the ``init`` checkpoint's weights and info (a fine-tune keeps its base's
    input spec and jaw size: they describe the camera view and the gripper, not the new scenes).

    Only the support surface's degree may be changed from the base's, on request: the weights then
    learn the new depth normalisation from where they are (a cheap probe of an input change).
    """
    # channels_last lets oneDNN pick its fast convolution kernels: ~2x faster training on CPU.
    model = rescnn(in_channels=cfg.in_channels).to(device, memory_format=torch.channels_last)
    if cfg.init is None:
        spec = InputSpec(in_channels=cfg.in_channels, support_degree=cfg.support_degree or InputSpec.support_degree)
        return model, ModelInfo(spec=spec, jaw_fraction=jaw_fraction(data.train_scenes))
    base, info, _ = load_model(cfg.init, device)
    if (info.spec.in_channels, cfg.in_channels) == (3, 4):
        return from_colour(model, base, cfg, data)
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
    freeze(model, cfg.freeze)
    return model, replace(info, spec=spec)


def from_colour(
    model: torch.nn.Module, base: torch.nn.Module, cfg: TrainConfig, data: TrainingData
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
    freeze(model, cfg.freeze)
    spec = InputSpec(in_channels=4, support_degree=cfg.support_degree or InputSpec.support_degree)
    log.info("%s is an RGB network: its weights start the RGB-D one, depth filters at zero", cfg.init)
    return model, ModelInfo(spec=spec, jaw_fraction=jaw_fraction(data.train_scenes))


def freeze(model: torch.nn.Module, what: str) -> None:
    """``encoder``: only the decoder and heads learn; ``bn``: BatchNorm keeps the base's statistics.

    A handful of scenes repeated for hundreds of steps is a poor sample of the world: BatchNorm
    statistics re-estimated on it drift toward those scenes, and an encoder trained on it forgets
    the features the base learned from every other object.
    """
    if what == "encoder":
        model.encoder.requires_grad_(False)
    if what in ("bn", "encoder"):
        for m in batchnorms(model):
            m.requires_grad_(False)


def batchnorms(model: torch.nn.Module) -> list[torch.nn.Module]:
    return [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]


def train_mode(model: torch.nn.Module, freeze: str) -> None:
    """Train mode, except that frozen BatchNorm layers keep normalising with the base's statistics."""
    model.train()
    if freeze == "none":
        return
    for m in batchnorms(model):
        m.eval()
    if freeze == "encoder":
        model.encoder.eval()
