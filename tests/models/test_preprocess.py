"""The depth channel: height above a fitted support surface, whatever the depth convention."""

import numpy as np
import pytest

from models.datasets import read_depth, read_rgb
from models.pipeline import prepare_view
from models.preprocess import InputSpec
from models.views import ObjectView, object_roi

FOCAL_PX = 525.0  # a Kinect-class 640 x 480 camera, Cornell's
BOX_M = 0.02


def _tilted_table(as_range: bool, box_at: tuple[int, int] = (330, 250)) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a table tilted 20 deg toward the camera, 75 cm away, with a 2 cm box on it.

    ``as_range``: the distance along each pixel's ray (Cornell's TIFFs), else Z (a RealSense's).
    """
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    x, y = (u - 320) / FOCAL_PX, (v - 240) / FOCAL_PX
    tilt = np.deg2rad(20.0)
    offset = np.full(u.shape, 0.75 * np.cos(tilt))
    box = (np.abs(u - box_at[0]) < 30) & (np.abs(v - box_at[1]) < 20)
    offset[box] -= BOX_M  # the box's top: a parallel plane 2 cm nearer along the table's normal
    z = offset / (np.cos(tilt) - np.sin(tilt) * y)
    depth = z * np.sqrt(1 + x * x + y * y) if as_range else z
    return depth.astype(np.float32), box


def _heights(depth: np.ndarray, degree: int) -> np.ndarray:
    spec = InputSpec(support_degree=degree)
    return prepare_view(np.zeros((*depth.shape, 3), np.uint8), depth, spec).prepared.tensor[-1] * spec.depth_range_m


@pytest.mark.parametrize("as_range", [False, True])
def test_a_quartic_support_flattens_a_tilted_table_in_either_depth_convention(as_range):
    depth, _ = _tilted_table(as_range)
    table = np.abs(_heights(depth, 4))
    table[90:134, 95:135] = 0  # the box's part of the view
    assert table.max() < 0.001


def test_a_quadratic_support_leaves_a_range_depth_table_bent():
    """Why 2 is not enough for Cornell: the bowl a plane makes in range depth is partly quartic."""
    depth, _ = _tilted_table(as_range=True)
    assert np.percentile(np.abs(_heights(depth, 2)), 99) > 0.008


@pytest.mark.parametrize("degree", [2, 4, 6])
def test_the_box_keeps_its_height_under_every_degree(degree):
    depth, _ = _tilted_table(as_range=True)
    box_top = _heights(depth, degree)[105:119, 105:125]  # inside the box's 60 x 40 px in the view
    # 2 cm along the normal reads 2 cm / cos(20 deg) along the ray.
    assert np.median(box_top) == pytest.approx(BOX_M / np.cos(np.deg2rad(20.0)), abs=0.0015)


def test_specs_written_before_the_degree_existed_read_as_quadratic():
    old = '{"depth_range_m": 0.15, "in_channels": 4, "size": 224, "width_scale": 100.0}'
    assert InputSpec.from_json(old).support_degree == 2
    assert InputSpec.from_json(InputSpec(support_degree=4).to_json()).support_degree == 4
    for degree in (0, 7):
        with pytest.raises(ValueError, match="support_degree"):
            InputSpec(support_degree=degree)


@pytest.mark.data
def test_a_quartic_support_flattens_the_real_cornell_table(cornell_root):
    """On a real Cornell frame a quadratic leaves the table bent by 1-2 cm, as tall as a marker."""
    stem = cornell_root / "01" / "pcd0110"
    rgb, depth = read_rgb(stem.with_name("pcd0110r.png")), read_depth(stem.with_name("pcd0110d.tiff"))
    flat = {
        d: np.mean(np.abs(prepare_view(rgb, depth, InputSpec(support_degree=d)).prepared.tensor[-1] * 0.15) < 0.01)
        for d in (2, 4)
    }
    assert flat[2] < 0.4 and flat[4] > 0.6, flat


def test_the_object_view_centres_on_what_stands_on_the_table():
    depth, _ = _tilted_table(as_range=True, box_at=(420, 300))
    x, y, w, h = object_roi(depth, ObjectView(zoom=1.4))
    assert w == h == round(480 / 1.4)
    assert abs(x + w / 2 - 420) < 4 and abs(y + h / 2 - 300) < 4


def test_the_object_view_ignores_the_surroundings_at_the_views_edge():
    """A wall along the top of the view stands up too, but it is not on the table."""
    depth, _ = _tilted_table(as_range=True, box_at=(420, 300))
    depth[:40] -= 0.2  # 20 cm nearer the camera across the top rows
    x, y, w, h = object_roi(depth, ObjectView(zoom=1.4))
    assert abs(x + w / 2 - 420) < 4 and abs(y + h / 2 - 300) < 4


def test_the_object_view_falls_back_to_the_centre_at_the_same_scale():
    flat, _ = _tilted_table(as_range=True, box_at=(-100, -100))  # the box outside the frame
    side = round(480 / 1.2)
    assert object_roi(flat, ObjectView(zoom=1.2)) == ((640 - side) // 2, (480 - side) // 2, side, side)
    depth, _ = _tilted_table(as_range=True, box_at=(420, 300))
    assert object_roi(depth, ObjectView(zoom=1.2), centred=True) == object_roi(flat, ObjectView(zoom=1.2))
    for bad in (dict(zoom=0.9), dict(min_height_m=0.0), dict(support_degree=9)):
        with pytest.raises(ValueError):
            ObjectView(**bad)
