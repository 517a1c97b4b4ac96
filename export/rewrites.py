"""Exact ONNX graph rewrite: transposed convolution -> convolution (+ DepthToSpace).

A transposed convolution whose output is exactly
``stride x`` its input (``kernel - 2 * pad == stride``) is the same linear map as an ordinary
convolution producing ``stride**2`` phase images, interleaved by ``DepthToSpace``:

    y[o, s*m + a, s*n + b] = sum_{c, dy, dx} x[c, m + dy, n + dx] * W[c, o, a + p - s*dy, b + p - s*dx]

For stride 1 this is the textbook "flip the kernel and swap its in/out axes" rule; for our
stride-2, 4x4, pad-1 upsamplers it is a 3x3 convolution to ``4 * C_out`` channels. A ReLU that
follows moves in front of ``DepthToSpace`` (an elementwise op commutes with a permutation), so
onnxruntime fuses it into the convolution.

Where it pays (measured in ``benchmarks/results/model_speed.json``): stride 1 (a large-kernel
stride-1 ConvTranspose is onnxruntime's slowest CPU kernel; as a Conv it runs on the fast path),
and before INT8 quantization, where onnxruntime's QDQ flow leaves ConvTranspose in fp32 but
quantizes Conv. For a stride-2 fp32 graph the extra zero taps (a 3x3 kernel for 2x2 live ones) and
the DepthToSpace layout change cost more than they save on the CPU EP, and TensorRT runs
ConvTranspose natively, so the fp32 file keeps it.

No onnx tool does this rewrite (onnxruntime's optimiser and onnxsim keep ConvTranspose), hence
the hand-written pass.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import helper, numpy_helper

__all__ = ["convtranspose_to_subpixel", "subpixel_weights"]


def subpixel_weights(
    weight: np.ndarray, bias: np.ndarray | None, stride: int, pad: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Conv weights ``(s*s*C_out, C_in, k', k')``, bias and conv padding equal to a ConvTranspose.

    ``weight`` is the ConvTranspose kernel ``(C_in, C_out, k, k)``; requires ``k - 2*pad == stride``.
    """
    cin, cout, k, _ = weight.shape
    if k - 2 * pad != stride:
        raise ValueError(f"kernel {k}, pad {pad}, stride {stride}: output is not exactly stride x input")
    taps = [(a, ky, (a + pad - ky) // stride) for a in range(stride) for ky in range(k) if (a + pad - ky) % stride == 0]
    offsets = [d for _, _, d in taps]
    lo, hi = min(offsets), max(offsets)
    if -lo != hi:
        raise ValueError(f"asymmetric conv padding ({-lo}, {hi}) is not supported")
    size = hi - lo + 1
    out = np.zeros((cout, stride, stride, cin, size, size), dtype=weight.dtype)
    for a, ky, dy in taps:
        for b, kx, dx in taps:
            out[:, a, b, :, dy - lo, dx - lo] = weight[:, :, ky, kx].T
    b = np.zeros(cout, weight.dtype) if bias is None else bias
    return out.reshape(cout * stride * stride, cin, size, size), np.repeat(b, stride * stride), hi


def _attrs(node: onnx.NodeProto) -> dict[str, object]:
    return {a.name: helper.get_attribute_value(a) for a in node.attribute}


def _rewritable(node: onnx.NodeProto, init: dict[str, onnx.TensorProto]) -> tuple[int, int] | None:
    """(stride, pad) if ``node`` is a square, ungrouped ConvTranspose with constant weights we can rewrite."""
    if node.op_type != "ConvTranspose" or node.input[1] not in init:
        return None
    at = _attrs(node)
    k = list(at.get("kernel_shape", numpy_helper.to_array(init[node.input[1]]).shape[2:]))
    strides, pads = list(at.get("strides", [1, 1])), list(at.get("pads", [0, 0, 0, 0]))
    plain = (
        at.get("group", 1) == 1
        and list(at.get("dilations", [1, 1])) == [1, 1]
        and not any(at.get("output_padding", [0, 0]))
        and "output_shape" not in at
        and at.get("auto_pad", b"NOTSET") in (b"NOTSET", "NOTSET")
    )
    square = len(k) == 2 and k[0] == k[1] and strides[0] == strides[1] and len(set(pads)) == 1
    if plain and square and k[0] - 2 * pads[0] == strides[0]:
        return strides[0], pads[0]
    return None


def convtranspose_to_subpixel(model: onnx.ModelProto) -> onnx.ModelProto:
    """Replace every rewritable ConvTranspose by Conv (+ Relu) + DepthToSpace; returns a new model."""
    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    init = {t.name: t for t in graph.initializer}
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for n in graph.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    new_nodes, dropped = [], set()
    for node in graph.node:
        if id(node) in dropped:
            continue
        geometry = _rewritable(node, init)
        if geometry is None:
            new_nodes.append(node)
            continue
        stride, pad = geometry
        w = numpy_helper.to_array(init[node.input[1]])
        b = numpy_helper.to_array(init[node.input[2]]) if len(node.input) > 2 and node.input[2] else None
        cw, cb, cpad = subpixel_weights(w, b, stride, pad)
        wname, bname = f"{node.name}_subpixel_W", f"{node.name}_subpixel_B"
        graph.initializer.extend([numpy_helper.from_array(cw, wname), numpy_helper.from_array(cb, bname)])
        out = node.output[0]
        users = consumers.get(out, [])
        relu = (
            users[0]
            if len(users) == 1 and users[0].op_type == "Relu" and out not in {o.name for o in graph.output}
            else None
        )
        final = relu.output[0] if relu is not None else out
        conv_out = f"{node.name}_phases" if stride > 1 else final
        pre = conv_out if relu is None else f"{node.name}_phases_linear"
        new_nodes.append(
            helper.make_node(
                "Conv",
                [node.input[0], wname, bname],
                [pre],
                name=f"{node.name}_subpixel",
                kernel_shape=list(cw.shape[2:]),
                pads=[cpad] * 4,
                strides=[1, 1],
            )
        )
        if relu is not None:
            new_nodes.append(helper.make_node("Relu", [pre], [conv_out], name=f"{relu.name}_phases"))
            dropped.add(id(relu))
        if stride > 1:
            new_nodes.append(
                helper.make_node(
                    "DepthToSpace",
                    [conv_out],
                    [final],
                    name=f"{node.name}_interleave",
                    blocksize=stride,
                    mode="CRD",
                )
            )
    del graph.node[:]
    graph.node.extend(new_nodes)
    used = {i for n in graph.node for i in n.input}
    keep = [t for t in graph.initializer if t.name in used]
    del graph.initializer[:]
    graph.initializer.extend(keep)
    return model
