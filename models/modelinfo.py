"""What travels with a set of weights: input spec, decoding constants, provenance.

Checkpoints store it as a dict, ONNX files as ``metadata_props`` strings; evaluation and serving
read it back instead of repeating the numbers.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from models.preprocess import InputSpec

__all__ = ["ModelInfo", "checkpoint_version", "read_metadata", "scene_digest"]


def scene_digest(rgb: np.ndarray) -> str:
    """A short fingerprint of a frame's colour pixels: how a model remembers which frames it trained on,
    so that it is never judged on them (16 hex digits of the sha256 of the pixels and their shape)."""
    pixels = np.ascontiguousarray(rgb)
    return hashlib.sha256(repr(pixels.shape).encode() + pixels.tobytes()).hexdigest()[:16]


@dataclass(frozen=True)
class ModelInfo:
    name: str = "rescnn-cornell"
    version: str = "0.0.0"
    spec: InputSpec = field(default_factory=InputSpec)
    jaw_fraction: float = 0.05  # gripper jaw size as a fraction of the frame's short side
    training_data: str = ""
    checkpoint_sha256: str = ""
    base_model: str = ""  # a fine-tune's starting point: "NAME VERSION (sha256 ...)"; empty if trained from scratch
    trained_on: tuple[str, ...] = ()  # scene_digest of every RGB-D frame it trained on; empty: not recorded

    def jaw_size(self, frame_shape: tuple[int, int], scale: float) -> float:
        """Jaw size in network-input pixels for a frame of ``frame_shape`` viewed at ``scale``."""
        return self.jaw_fraction * min(frame_shape) * scale

    def to_metadata(self) -> dict[str, str]:
        d = asdict(self)
        d["spec"] = self.spec.to_json()
        return {k: v if isinstance(v, str) else json.dumps(v) for k, v in d.items()}

    @classmethod
    def from_metadata(cls, props: dict[str, str]) -> ModelInfo:
        missing = [k for k in ("name", "version", "spec", "jaw_fraction") if k not in props]
        if missing:
            raise ValueError(f"model metadata lacks {missing}; was the file written by `grasp export`?")
        return cls(
            name=props["name"],
            version=props["version"],
            spec=InputSpec.from_json(props["spec"]),
            jaw_fraction=float(props["jaw_fraction"]),
            training_data=props.get("training_data", ""),
            checkpoint_sha256=props.get("checkpoint_sha256", ""),
            base_model=props.get("base_model", ""),
            trained_on=tuple(json.loads(props.get("trained_on", "[]"))),
        )


def read_metadata(path: Path) -> dict[str, str]:
    """The ``metadata_props`` of an ONNX file, read with ``onnx`` (the training extra: the service
    reads them from its onnxruntime session instead)."""
    import onnx

    return {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}


def checkpoint_version(base: Path, info: ModelInfo, sha256: str) -> str:
    """The version of checkpoint ``base`` (its ``info`` and ``sha256`` already read); a ``.pt``
    written before versions were stored in it takes the version of the ONNX file beside it, if that
    file says it was exported from this very checkpoint."""
    if info.version != "0.0.0":
        return info.version
    onnx = Path(base).with_suffix(".onnx")
    props = read_metadata(onnx) if onnx.exists() else {}
    return props.get("version", "0.0.0") if props.get("checkpoint_sha256") == sha256 else "0.0.0"
