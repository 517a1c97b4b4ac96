"""Checkpoints (weights + :class:`ModelInfo` + the recipe) and a torch predictor over them."""

from __future__ import annotations

import hashlib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from models.modelinfo import ModelInfo
from models.network import ResCNN, rescnn
from models.pipeline import Maps
from models.preprocess import InputSpec

__all__ = ["TorchPredictor", "file_sha256", "load_model", "save_checkpoint"]


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_checkpoint(path: Path, model: torch.nn.Module, info: ModelInfo, **extra: object) -> None:
    """Write atomically: a resumable run killed mid-write must not lose its last good checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    info_dict = asdict(info)
    torch.save({"model": model.state_dict(), "info": info_dict, **extra}, tmp)
    tmp.replace(path)


def _info_from_dict(d: dict) -> ModelInfo:
    return ModelInfo(**{**d, "spec": InputSpec(**d["spec"]), "trained_on": tuple(d.get("trained_on", ()))})


def load_model(path: Path, device: str = "cpu") -> tuple[ResCNN, ModelInfo, dict]:
    """The network in eval mode, its info, and the raw checkpoint (for resuming)."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location=device, weights_only=False)
        info = _info_from_dict(ckpt["info"])
    except (OSError, RuntimeError, KeyError, TypeError, EOFError) as exc:
        raise ValueError(f"{path}: not a Res-CNN checkpoint ({exc})") from exc
    model = rescnn(in_channels=info.spec.in_channels).to(device)
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, info, ckpt


class TorchPredictor:
    """PyTorch eager inference, for evaluation of checkpoints and as the export parity reference."""

    def __init__(self, model: ResCNN, info: ModelInfo, device: str = "cpu") -> None:
        self.model = model.eval().to(device)
        self.info = info
        self.device = device
        self.any_size = True  # fully convolutional: any multiple of the stride

    @classmethod
    def from_checkpoint(cls, path: Path, device: str = "cpu") -> TorchPredictor:
        model, info, _ = load_model(path, device)
        return cls(model, info, device)

    @torch.inference_mode()
    def predict(self, batch: np.ndarray) -> Maps:
        x = torch.from_numpy(np.ascontiguousarray(batch, dtype=np.float32)).to(self.device)
        heads = self.model(x)
        return tuple(h[:, 0].float().cpu().numpy() for h in heads)  # type: ignore[return-value]
