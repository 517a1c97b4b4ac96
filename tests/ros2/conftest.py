"""A real `grasp ros2` process shared by the ROS 2 tests that talk to it over DDS."""

from __future__ import annotations

import random
import struct
from collections.abc import Iterator

import cv2
import httpx
import numpy as np
import pytest

from service.imageio import encode_depth, encode_rgb
from tests.conftest import DEFAULT_ONNX, require

TOP_K = 3


@pytest.fixture(scope="session")
def bridge(tmp_path_factory) -> Iterator:
    """`grasp ros2` with the default topics on a domain apart from any ROS graph on this host."""
    pytest.importorskip("cyclonedds", reason="the ros2 extra (cyclonedds) is not installed")
    from benchmarks.ros2_peer import running_bridge

    log = tmp_path_factory.mktemp("ros2") / "bridge.log"
    with running_bridge(require(DEFAULT_ONNX), random.randint(100, 200), log, ("--top-k", str(TOP_K))) as b:
        yield b
        assert b.proc.poll() is None, b.output()
        b.proc.terminate()
        assert b.proc.wait(20) == 0, b.output()


def detect(url: str, rgb: np.ndarray, depth: np.ndarray, k: tuple[float, ...] | None) -> list[dict]:
    """/detect's grasps for the frame (colour PNG, depth 16-bit PNG or float TIFF), with intrinsics ``k``."""
    kind = "tiff" if depth.dtype == np.float32 else "png"
    files = {"rgb": encode_rgb(rgb), "depth": (f"d.{kind}", encode_depth(depth, kind), f"image/{kind}")}
    data = {"top_k": str(TOP_K)}
    if k is not None:
        data |= dict(zip(("fx", "fy", "cx", "cy"), map(str, k), strict=True))
    r = httpx.post(f"{url}/detect", files=files, data=data, timeout=60)
    assert r.status_code == 200, r.text
    return r.json()["grasps"]


def compressed_depth_32fc1(depth_m: np.ndarray, depth_max: float = 10.0, quantization: float = 100.0) -> bytes:
    """compressed_depth_image_transport's 32FC1 encoding, written from its codec.cpp: a ConfigHeader
    (format 0, depthQuantA, depthQuantB) then quantised inverse depth in a 16-bit PNG."""
    quant_a = np.float32(quantization * (quantization + 1.0))
    quant_b = np.float32(1.0 - quant_a / depth_max)
    inverse = np.where(depth_m < depth_max, quant_a / depth_m + quant_b, 0).astype(np.uint16)
    return struct.pack("<iff", 0, quant_a, quant_b) + cv2.imencode(".png", inverse)[1].tobytes()
