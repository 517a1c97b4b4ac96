"""Header parsing and decoding of uploads, on real files and crafted ones (no server needed)."""

import cv2
import numpy as np
import pytest

from service.errors import InputError
from service.imageio import FrameLimits, decode_depth, decode_rgb, read_header
from tests.service.test_hostile import bomb_png

LIMITS = FrameLimits(max_pixels=4096 * 3072, max_side=4096, min_side=16)


def test_headers_of_real_cornell_files(cornell_root):
    rgb = next(cornell_root.rglob("pcd0100r.png")).read_bytes()
    tiff = next(cornell_root.rglob("pcd0100d.tiff")).read_bytes()
    assert read_header(rgb, "rgb").describe() == "8-bit 3-channel PNG"
    h = read_header(tiff, "depth")
    assert (h.width, h.height, h.bits, h.channels, h.sample) == (640, 480, 32, 1, "float")


def test_lzw_tiff_from_jacquard_decodes(jacquard_root):
    path = next(jacquard_root.rglob("*_stereo_depth.tiff"))
    depth = decode_depth(path.read_bytes(), 0.001, LIMITS)
    assert depth.shape == (1024, 1024) and depth.dtype == np.float32
    assert np.nanmin(depth) > 0 and np.isnan(depth).any()  # -1 "invalid" readings became holes


def test_jpeg_rgb_and_header():
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    data = cv2.imencode(".jpg", img)[1].tobytes()
    h = read_header(data, "rgb")
    assert (h.format, h.width, h.height, h.channels) == ("jpeg", 64, 48, 3)
    assert decode_rgb(data, LIMITS).shape == (48, 64, 3)


def test_png_depth_scale_and_holes():
    mm = np.full((32, 32), 1234, np.uint16)
    mm[0, 0] = 0
    depth = decode_depth(cv2.imencode(".png", mm)[1].tobytes(), 0.001, LIMITS)
    assert depth[1, 1] == pytest.approx(1.234)
    assert np.isnan(depth[0, 0])


def test_bomb_is_refused_from_its_header_alone():
    with pytest.raises(InputError) as err:
        decode_rgb(bomb_png(200_000, 200_000), LIMITS)
    assert err.value.status == 413 and "200000x200000" in err.value.message


def test_rgb_channel_order_is_rgb():
    bgr = np.zeros((20, 20, 3), np.uint8)
    bgr[..., 2] = 255  # red in OpenCV's BGR
    assert decode_rgb(cv2.imencode(".png", bgr)[1].tobytes(), LIMITS)[0, 0].tolist() == [255, 0, 0]
