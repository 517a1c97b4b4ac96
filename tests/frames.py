"""Frames made in the test: objects on a tilted table, for tests that need *a* frame, not the data.

Depth is Z (a RealSense's convention) of a table tilted 20 deg toward a 640 x 480 camera 75 cm
away; each object is a box whose top is a plane ``height_m`` nearer along the table's normal
(0 for a flat thing, which only its colour shows). Colour: a pale, slightly noisy table; objects
in their own colour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.datasets import Scene
from models.geometry import Grasp

FOCAL_PX = 525.0
TABLE_RGB = (226, 222, 218)


@dataclass(frozen=True)
class Thing:
    centre: tuple[int, int]  # x, y in frame pixels
    size: tuple[int, int]  # w, h in frame pixels
    height_m: float = 0.03
    colour: tuple[int, int, int] = (40, 60, 160)

    def grasp(self) -> Grasp:
        """A rectangle across the box's short side: the opening spans it, centred."""
        w, h = self.size
        across_x = w <= h
        opening = (w if across_x else h) * 1.2
        return Grasp(self.centre, 0.0 if across_x else np.pi / 2, opening, 0.5 * (h if across_x else w))


def tabletop(things: list[Thing], shape: tuple[int, int] = (480, 640), seed: int = 0) -> Scene:
    """A scene of ``things`` on the tilted table, each labelled with one grasp across it."""
    rows, cols = shape
    v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
    y = (v - rows / 2) / FOCAL_PX
    tilt = np.deg2rad(20.0)
    offset = np.full(u.shape, 0.75 * np.cos(tilt))
    rng = np.random.default_rng(seed)
    rgb = np.clip(np.array(TABLE_RGB) + rng.normal(0, 2, (rows, cols, 3)), 0, 255)
    for t in things:
        (cx, cy), (w, h) = t.centre, t.size
        box = (np.abs(u - cx) < w / 2) & (np.abs(v - cy) < h / 2)
        offset[box] -= t.height_m
        rgb[box] = t.colour
    depth = offset / (np.cos(tilt) - np.sin(tilt) * y)
    return Scene("tabletop", None, rgb.astype(np.uint8), depth.astype(np.float32), [t.grasp() for t in things])


def frame_files(scene: Scene) -> dict[str, tuple[str, bytes, str]]:
    """``scene`` as a camera's own files for ``/detect``: an 8-bit colour PNG and a float32 depth TIFF in metres."""
    from service.imageio import encode_depth, encode_rgb

    return {
        "rgb": ("rgb.png", encode_rgb(scene.rgb), "image/png"),
        "depth": ("depth.tiff", encode_depth(scene.depth, "tiff"), "image/tiff"),
    }
