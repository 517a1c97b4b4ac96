"""Exact ONNX graph rewrites of transposed convolutions, for onnxruntime's CPU execution provider.

1. :func:`upsample_heads_in_phase_space` (applied to every exported file): the 224 x 224 upsampler
   and the 1x1 heads run on the four phase images; only the heads' four channels are interleaved.
2. :func:`convtranspose_to_subpixel` (applied before INT8 quantization): see below.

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
    _drop_unused_initializers(graph)
    return model


def _drop_unused_initializers(graph: onnx.GraphProto) -> None:
    """Weights of replaced nodes would otherwise stay in the file, doubling its size."""
    used = {i for n in graph.node for i in n.input}
    keep = [t for t in graph.initializer if t.name in used]
    del graph.initializer[:]
    graph.initializer.extend(keep)


def _phase_weights(weight: np.ndarray, bias: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """A 2x2 conv (padding 1) computing the four phases of a 4x4, stride-2, pad-1 ConvTranspose.

    Conv output (row m + a, col n + b), channels ``[p * C_out, (p + 1) * C_out)`` with
    ``p = 2a + b``, equals ConvTranspose output (2m + a, 2n + b): the same multiply-accumulates as
    the transposed convolution, none wasted on zero taps.
    """
    cin, cout, _, _ = weight.shape
    out = np.zeros((2, 2, cout, cin, 2, 2), dtype=weight.dtype)
    for a in range(2):
        for u in range(2):
            ky = a + 1 - 2 * (a - 1 + u)
            for b in range(2):
                for v in range(2):
                    kx = b + 1 - 2 * (b - 1 + v)
                    out[a, b, :, :, u, v] = weight[:, :, ky, kx].T
    bias = np.zeros(cout, weight.dtype) if bias is None else bias
    return out.reshape(4 * cout, cin, 2, 2), np.tile(bias, 4)


def upsample_heads_in_phase_space(model: onnx.ModelProto) -> onnx.ModelProto:
    """Run the last upsampling and the 1x1 heads on the four phase images, interleave only the heads.

    Pattern: ConvTranspose(4x4, stride 2, pad 1) -> Relu -> n x (1x1 Conv -> activation -> output).
    A 1x1 convolution and an elementwise activation commute with interleaving pixels, so the heads
    can run on the phase images (block-diagonal 1x1 weights) and DepthToSpace then moves n channels
    instead of C_out: the full-resolution ConvTranspose, onnxruntime's slowest CPU kernel here,
    becomes a 2x2 Conv of the same multiply-accumulates. Exact up to float rounding. A graph
    without the pattern is returned unchanged.
    """
    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    init = {t.name: t for t in graph.initializer}
    producer = {o: n for n in graph.node for o in n.output}
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for n in graph.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    acts = [producer[o.name] for o in graph.output]
    convs = [producer.get(a.input[0]) for a in acts]
    if not all(c is not None and c.op_type == "Conv" and c.input[1] in init for c in convs):
        return model
    shared = {c.input[0] for c in convs}
    relu = producer.get(next(iter(shared))) if len(shared) == 1 else None
    up = producer.get(relu.input[0]) if relu is not None and relu.op_type == "Relu" else None
    if up is None or _rewritable(up, init) != (2, 1) or len(consumers[up.output[0]]) != 1:
        return model
    if len(consumers[relu.output[0]]) != len(convs):
        return model
    heads_w = [numpy_helper.to_array(init[c.input[1]]) for c in convs]
    if any(w.shape[0] != 1 or w.shape[2:] != (1, 1) for w in heads_w):
        return model

    w = numpy_helper.to_array(init[up.input[1]])
    b = numpy_helper.to_array(init[up.input[2]]) if len(up.input) > 2 and up.input[2] else None
    cout, n = w.shape[1], len(convs)
    pw, pb = _phase_weights(w, b)
    hw = np.zeros((4 * n, 4 * cout, 1, 1), dtype=w.dtype)
    hb = np.zeros(4 * n, dtype=w.dtype)
    for h, (conv, weight) in enumerate(zip(convs, heads_w, strict=True)):
        bias = float(numpy_helper.to_array(init[conv.input[2]])[0]) if len(conv.input) > 2 and conv.input[2] else 0.0
        for p in range(4):
            hw[p * n + h, p * cout : (p + 1) * cout, 0, 0] = weight[0, :, 0, 0]
            hb[p * n + h] = bias
    tag = up.name or "upsample"
    names = {k: f"{tag}_phase_{k}" for k in ("W", "B", "HW", "HB", "conv", "relu", "heads", "all", "full")}
    consts = [
        numpy_helper.from_array(pw, names["W"]),
        numpy_helper.from_array(pb, names["B"]),
        numpy_helper.from_array(hw, names["HW"]),
        numpy_helper.from_array(hb, names["HB"]),
    ]
    nodes = [
        helper.make_node(
            "Conv",
            [up.input[0], names["W"], names["B"]],
            [names["conv"]],
            name=names["conv"],
            kernel_shape=[2, 2],
            pads=[1, 1, 1, 1],
        ),
        helper.make_node("Relu", [names["conv"]], [names["relu"]], name=names["relu"]),
        helper.make_node(
            "Conv",
            [names["relu"], names["HW"], names["HB"]],
            [names["heads"]],
            name=names["heads"],
            kernel_shape=[1, 1],
        ),
    ]
    # Phase (a, b) sits at row offset a and column offset b of the (H + 1) x (W + 1) conv output.
    big = np.iinfo(np.int64).max
    phases = []
    for p, (a, bb) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        starts, ends = f"{tag}_p{p}_starts", f"{tag}_p{p}_ends"
        consts.append(numpy_helper.from_array(np.array([p * n, a, bb], np.int64), starts))
        consts.append(
            numpy_helper.from_array(
                np.array([(p + 1) * n, -1 if a == 0 else big, -1 if bb == 0 else big], np.int64), ends
            )
        )
        phases.append(f"{tag}_p{p}")
        nodes.append(
            helper.make_node("Slice", [names["heads"], starts, ends, f"{tag}_axes"], [phases[-1]], name=phases[-1])
        )
    consts.append(numpy_helper.from_array(np.array([1, 2, 3], np.int64), f"{tag}_axes"))
    nodes.append(helper.make_node("Concat", phases, [names["all"]], name=names["all"], axis=1))
    nodes.append(
        helper.make_node("DepthToSpace", [names["all"]], [names["full"]], name=names["full"], blocksize=2, mode="DCR")
    )
    split = [f"{tag}_head{h}" for h in range(n)]
    nodes.append(helper.make_node("Split", [names["full"]], split, name=f"{tag}_split", axis=1))
    for act, src in zip(acts, split, strict=True):
        nodes.append(helper.make_node(act.op_type, [src], list(act.output), name=act.name))

    replaced = {id(x) for x in (up, relu, *convs, *acts)}
    kept = [x for x in graph.node if id(x) not in replaced]
    del graph.node[:]
    graph.node.extend(kept + nodes)
    graph.initializer.extend(consts)
    _drop_unused_initializers(graph)
    return model
