"""A real `grasp ros2` process shared by the ROS 2 tests that talk to it over DDS."""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest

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
