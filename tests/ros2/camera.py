"""Where the image smoke test (``tests/image/smoke.py``) finds the DDS camera peer; it lives in
``benchmarks/ros2_peer.py`` so the latency benchmark can use the same one."""

from benchmarks.ros2_peer import Camera, K

__all__ = ["Camera", "K"]
