"""Static INT8 (QDQ, per-channel) quantization with onnxruntime.quantization, calibrated on real frames.

Before quantizing, the transposed convolutions become Conv + DepthToSpace
(:func:`export.rewrites.convtranspose_to_subpixel`): onnxruntime's QDQ flow leaves ConvTranspose in
fp32. Conv, the residual Add and Relu are quantized (measured: Conv alone 0.63 x fp32 latency,
with Add and Relu 0.51 x, with DepthToSpace too 0.60 x). The four 1x1 heads and their sigmoid/tanh
stay fp32: they cost <1 % of the multiply-accumulates, and an 8-bit quality map would turn
neighbouring peaks into ties and move the chosen grasp.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from export.rewrites import convtranspose_to_subpixel
from models.datasets import Scene
from models.pipeline import prepare_view
from models.preprocess import InputSpec
from models.views import View

__all__ = ["FrameReader", "quantize_int8"]

log = logging.getLogger(__name__)


class FrameReader(CalibrationDataReader):
    """Feeds preprocessed real frames, one at a time, exactly as the service would see them
    through each of ``views`` (the object view's square and, for a file of any size, the table view)."""

    def __init__(self, scenes: Sequence[Scene], spec: InputSpec, input_name: str, views: Sequence[View]) -> None:
        self._inputs = [prepare_view(s.rgb, s.depth, spec, v).prepared.tensor[None] for v in views for s in scenes]
        self._name = input_name
        self._it: Iterator[np.ndarray] = iter(self._inputs)

    def get_next(self) -> dict[str, np.ndarray] | None:
        x = next(self._it, None)
        return None if x is None else {self._name: x}

    def rewind(self) -> None:
        self._it = iter(self._inputs)


def _head_nodes(model: onnx.ModelProto) -> list[str]:
    """The convolutions nearest the graph outputs (the heads), found through data-movement ops."""
    producer = {o: n for n in model.graph.node for o in n.output}
    heads = set()
    for out in model.graph.output:
        node = producer[out.name]
        while node is not None and node.op_type != "Conv":
            node = producer.get(node.input[0])
        if node is not None:
            heads.add(node.name)
    return sorted(heads)


def quantize_int8(fp32: Path, out: Path, scenes: Sequence[Scene], spec: InputSpec, views: Sequence[View]) -> Path:
    """Write an INT8 QDQ copy of ``fp32``; the metadata block is carried over unchanged."""
    if not scenes:
        raise ValueError("INT8 calibration needs real frames; none were given")
    src = onnx.load(str(fp32))
    with tempfile.TemporaryDirectory() as tmp:
        # onnxruntime's QDQ flow keeps ConvTranspose in fp32; as Conv + DepthToSpace it runs in INT8.
        subpixel, pre = Path(tmp) / "subpixel.onnx", Path(tmp) / "pre.onnx"
        onnx.save(convtranspose_to_subpixel(src), str(subpixel))
        quant_pre_process(str(subpixel), str(pre), skip_symbolic_shape=True)
        reader = FrameReader(scenes, spec, src.graph.input[0].name, views)
        log.info("calibrating INT8 on %d real frames through %d views", len(scenes), len(views))
        quantize_static(
            str(pre),
            str(out),
            reader,
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            op_types_to_quantize=["Conv", "Add", "Relu"],
            nodes_to_exclude=_head_nodes(src),
            calibrate_method=CalibrationMethod.MinMax,
        )
    q = onnx.load(str(out))
    del q.metadata_props[:]
    q.metadata_props.extend(src.metadata_props)
    text = f"int8 QDQ per-channel, MinMax on {len(scenes)} real frames x {len(views)} views"
    q.metadata_props.add(key="quantization", value=text)
    onnx.save(q, str(out))
    return out
