"""PyTorch checkpoint -> ONNX file the service (and TensorRT) can run.

Exporter and opset: the TorchScript exporter (``dynamo=False``) at opset 17. TensorRT 8.5
(JetPack 5) parses opsets up to 17 and TensorRT 10 (JetPack 6) reads 17 too; the dynamo exporter
emits opset 18 or newer only, which JetPack 5's parser rejects. The network is plain
Conv / ConvTranspose / Relu / Add / Sigmoid / Tanh, so nothing newer is needed.

The model is prepared before export (eval mode, BatchNorm folded into the preceding convolution,
including the transposed ones, which onnxruntime does not fold itself; dropout gone) and dry-run.
The graph is then rewritten (:mod:`export.rewrites`, exact): the full-resolution upsampling and the
four heads run on phase images, so onnxruntime's slow ConvTranspose kernel disappears from the
224 x 224 layer; ``subpixel=True`` also turns the remaining ConvTransposes into Conv + DepthToSpace.
"""

from __future__ import annotations

import copy
import itertools
import json
import logging
import warnings
from dataclasses import replace
from pathlib import Path

import onnx
import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from export.rewrites import convtranspose_to_subpixel, upsample_heads_in_phase_space
from models.checkpoint import file_sha256, load_model
from models.modelinfo import ModelInfo, checkpoint_version
from models.network import ResCNN
from models.signature import INPUT_NAME, OUTPUT_NAMES, STRIDE

__all__ = ["DEFAULT_OPSET", "export_checkpoint", "export_model", "fold_batchnorm"]

log = logging.getLogger(__name__)

DEFAULT_OPSET = 17


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """Fold every (Conv | ConvTranspose, BatchNorm) pair into one convolution (eval statistics).

    Exact up to float rounding: BN in eval mode is a per-channel affine map, which is absorbed
    into the convolution's weights and bias.
    """
    model = copy.deepcopy(model).eval()
    for parent in model.modules():
        names = list(parent._modules)
        for a, b in itertools.pairwise(names):
            conv, bn = parent._modules[a], parent._modules[b]
            if isinstance(conv, nn.Conv2d | nn.ConvTranspose2d) and isinstance(bn, nn.BatchNorm2d):
                parent._modules[a] = fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, nn.ConvTranspose2d))
                parent._modules[b] = nn.Identity()
    return model


def export_model(
    model: ResCNN,
    info: ModelInfo,
    out: Path,
    *,
    opset: int = DEFAULT_OPSET,
    dynamic_batch: bool = False,
    dynamic_size: bool = True,
    subpixel: bool = False,
    optimise: bool = True,
) -> Path:
    """Write ``model`` to ``out`` with named I/O and ``info`` as ``metadata_props``.

    ``dynamic_size``: height and width are free (any multiples of 8, the network's stride), so the
    service can show the network a whole table at the trained scale (:class:`models.views.TableView`);
    a TensorRT engine is then built for the shape a camera's frames give.
    """
    if opset < 13 or opset > 17:
        raise ValueError(f"opset {opset} is outside 13..17, the range both TensorRT 8.5 and 10 parse")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    prepared = (fold_batchnorm(model) if optimise else copy.deepcopy(model).eval()).cpu()
    spec = info.spec
    dummy = torch.zeros(1, spec.in_channels, spec.size, spec.size)
    with torch.inference_mode():
        prepared(dummy)  # dry run: fail here, with a torch error, not inside the exporter
    axes = {name: _free_axes(dynamic_batch, dynamic_size) for name in (INPUT_NAME, *OUTPUT_NAMES)}
    with warnings.catch_warnings():
        # Deliberate: the TorchScript exporter writes opset 17 (see the module docstring); torch
        # warns that it is legacy, and its own internals warn about each other.
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        torch.onnx.export(
            prepared,
            (dummy,),
            str(out),
            dynamo=False,
            opset_version=opset,
            input_names=[INPUT_NAME],
            output_names=list(OUTPUT_NAMES),
            dynamic_axes={k: v for k, v in axes.items() if v} or None,
            do_constant_folding=True,
        )
    proto = onnx.load(str(out))
    if optimise:
        proto = upsample_heads_in_phase_space(proto)
    if subpixel:
        proto = convtranspose_to_subpixel(proto)
    _write_metadata(proto, info, opset, dynamic_batch, dynamic_size)
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    log.info(
        "wrote %s (opset %d, %s batch, %s size)",
        out,
        opset,
        "dynamic" if dynamic_batch else "fixed",
        "any" if dynamic_size else "fixed",
    )
    return out


def _free_axes(dynamic_batch: bool, dynamic_size: bool) -> dict[int, str]:
    return ({0: "batch"} if dynamic_batch else {}) | ({2: "height", 3: "width"} if dynamic_size else {})


def _write_metadata(
    proto: onnx.ModelProto, info: ModelInfo, opset: int, dynamic_batch: bool, dynamic_size: bool
) -> None:
    spec = info.spec
    side = ["height", "width"] if dynamic_size else [spec.size, spec.size]
    props = info.to_metadata() | {
        "input": json.dumps(
            {
                "name": INPUT_NAME,
                "shape": ["batch" if dynamic_batch else 1, spec.in_channels, *side],
                "trained_size": spec.size,
                "size_multiple": STRIDE if dynamic_size else spec.size,
                "channels": list(spec.channels),
                "normalisation": (
                    "rgb / 255 minus the view's per-channel mean; depth: height above a robust "
                    f"degree-{spec.support_degree} polynomial fit of the support surface (metres) / "
                    f"{spec.depth_range_m}, clipped to [-1, 1], holes inpainted"
                ),
            }
        ),
        "outputs": json.dumps(
            {
                "quality": "grasp quality in [0, 1]",
                "cos2": "cos 2θ",
                "sin2": "sin 2θ",
                "width": f"opening / {spec.width_scale} input pixels",
            }
        ),
        "exporter": f"torch {torch.__version__} torchscript exporter, opset {opset}",
    }
    del proto.metadata_props[:]
    for key, value in sorted(props.items()):
        proto.metadata_props.add(key=key, value=value)
    proto.producer_name = "rescnn-grasp"
    proto.model_version = int(info.version.split(".")[0]) if info.version.split(".")[0].isdigit() else 0


def export_checkpoint(
    checkpoint: Path,
    out: Path,
    *,
    version: str | None = None,
    opset: int = DEFAULT_OPSET,
    dynamic_batch: bool = False,
    dynamic_size: bool = True,
) -> Path:
    """Export ``checkpoint``; ``version`` None: the one it carries (:func:`checkpoint_version`), refused if none."""
    model, info, _ = load_model(checkpoint)
    sha256 = file_sha256(checkpoint)
    version = version or checkpoint_version(checkpoint, info, sha256)
    if version == "0.0.0":
        raise ValueError(f"{checkpoint} carries no version: pass --version")
    info = replace(info, version=version, checkpoint_sha256=sha256)
    return export_model(model, info, out, opset=opset, dynamic_batch=dynamic_batch, dynamic_size=dynamic_size)
