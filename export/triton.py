"""A Triton Inference Server model repository for fleets that outgrow one box.

Layout: ``REPO/<name>/config.pbtxt`` and ``REPO/<name>/1/model.onnx``, served by the onnxruntime
backend with TensorRT as its GPU accelerator (fp16). Preprocessing and decoding stay with the
client (the robot), which reads the input spec from ``/model`` or the file's metadata.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import onnx

from models.signature import OUTPUT_NAMES

__all__ = ["write_triton_repository"]


def _dims(shape: onnx.TensorShapeProto) -> list[int]:
    return [d.dim_value if d.HasField("dim_value") else -1 for d in shape.dim]


def write_triton_repository(onnx_path: Path, repo: Path, name: str = "rescnn_grasp", max_batch: int = 8) -> Path:
    model = onnx.load(str(onnx_path), load_external_data=False)
    inp = model.graph.input[0]
    dims = _dims(inp.type.tensor_type.shape)
    dynamic = dims[0] == -1
    batch = max_batch if dynamic else 0
    tensor_dims = dims[1:] if dynamic else dims
    outs = {o.name: _dims(o.type.tensor_type.shape) for o in model.graph.output}
    lines = [
        f'name: "{name}"',
        'backend: "onnxruntime"',
        f"max_batch_size: {batch}",
        f'input [ {{ name: "{inp.name}" data_type: TYPE_FP32 dims: {tensor_dims} }} ]',
        "output [",
        ",\n".join(
            f'  {{ name: "{o}" data_type: TYPE_FP32 dims: {outs[o][1:] if dynamic else outs[o]} }}'
            for o in OUTPUT_NAMES
        ),
        "]",
        "instance_group [ { kind: KIND_GPU count: 1 } ]",
        "optimization { execution_accelerators { gpu_execution_accelerator : [ {",
        '  name : "tensorrt"',
        '  parameters { key: "precision_mode" value: "FP16" }',
        '  parameters { key: "max_workspace_size_bytes" value: "2147483648" }',
        '  parameters { key: "trt_engine_cache_enable" value: "1" }',
        '  parameters { key: "trt_engine_cache_path" value: "/tmp/triton_trt_cache" }',
        "} ] } }",
    ]
    if dynamic:
        lines.append("dynamic_batching { max_queue_delay_microseconds: 2000 }")
    target = Path(repo) / name
    (target / "1").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(onnx_path, target / "1" / "model.onnx")
    (target / "config.pbtxt").write_text("\n".join(lines) + "\n")
    return target
