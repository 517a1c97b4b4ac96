"""The network's signature as files and engines see it: tensor names and the stride its inputs keep.

Kept apart from :mod:`models.network` (which needs torch) so that the exporter, the ONNX engine
and a Triton repository read the names from one place without loading torch.
"""

from __future__ import annotations

__all__ = ["INPUT_NAME", "OUTPUT_NAMES", "STRIDE"]

INPUT_NAME = "input"
# The four per-pixel heads, in the order the network returns them (models.network.ResCNN.forward).
OUTPUT_NAMES = ("quality", "cos2", "sin2", "width")
STRIDE = 8  # the network's total stride: an input's sides must divide by it
