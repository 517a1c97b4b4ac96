"""Frame in, grasps out: the steps around the network, shared by evaluation and the service."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from models.geometry import DecodeParams, Grasp, decode_grasps, transform_grasps
from models.modelinfo import ModelInfo
from models.preprocess import ObjectView, Prepared, preprocess

__all__ = ["Maps", "Predictor", "detect_batch", "grasps_from_maps"]

Maps = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class Predictor(Protocol):
    """Anything that maps an ``(N, C, S, S)`` float32 batch to four ``(N, S, S)`` head maps."""

    info: ModelInfo

    def predict(self, batch: np.ndarray) -> Maps: ...


def grasps_from_maps(
    maps: Maps, prepared: Prepared, info: ModelInfo, frame_shape: tuple[int, int], params: DecodeParams
) -> list[Grasp]:
    """Decode one sample's maps and move the grasps into the pixels of the frame that was sent."""
    jaw = info.jaw_size(frame_shape, prepared.scale)
    grasps = decode_grasps(*maps, width_scale=info.spec.width_scale, jaw_size=jaw, params=params)
    return transform_grasps(grasps, prepared.to_frame())


def detect_batch(
    predictor: Predictor,
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    params: DecodeParams = DecodeParams(),
    view: ObjectView | None = ObjectView(),
) -> list[tuple[list[Grasp], Prepared, Maps]]:
    """Run a few (rgb, depth) frames through preprocess -> network -> decode in one batch.

    ``view``: the served object view by default; None shows the network each frame's centred square.
    """
    prepared = [preprocess(rgb, depth, predictor.info.spec, view=view) for rgb, depth in frames]
    q, c, s, w = predictor.predict(np.stack([p.tensor for p in prepared]))
    out = []
    for i, (p, (_, depth)) in enumerate(zip(prepared, frames, strict=True)):
        maps = (q[i], c[i], s[i], w[i])
        out.append((grasps_from_maps(maps, p, predictor.info, depth.shape, params), p, maps))
    return out
