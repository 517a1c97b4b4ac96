import math

import numpy as np
import pytest

from models.geometry import (
    DecodeParams,
    Grasp,
    angle_difference,
    encode_targets,
    grasp_matches,
    iou,
    smooth_maps,
    transform_grasps,
    wrap_angle,
)
from models.objects import rank_by_object
from models.pipeline import grasps_from_maps, prepare_view
from models.preprocess import InputSpec


def decode(quality, cos2, sin2, width, *, width_scale, jaw_size, params=DecodeParams()):
    """The served decoder on maps with no objects found: peaks ranked by quality alone."""
    smoothed = smooth_maps(quality, cos2, sin2, width, width_scale=width_scale, params=params)
    return rank_by_object(smoothed, None, jaw_size, params).grasps


def square(cx: float, cy: float, side: float, angle: float = 0.0) -> Grasp:
    return Grasp((cx, cy), angle, side, side)


class TestIoU:
    def test_identical(self):
        assert iou(square(10, 10, 4), square(10, 10, 4)) == pytest.approx(1.0)

    def test_disjoint(self):
        assert iou(square(0, 0, 2), square(10, 10, 2)) == 0.0

    def test_touching_edges_is_zero(self):
        assert iou(square(0, 0, 2), square(2, 0, 2)) == pytest.approx(0.0, abs=1e-6)

    def test_half_shifted_square(self):
        # Overlap 1 x 2 of two 2 x 2 squares: 2 / (4 + 4 - 2).
        assert iou(square(0, 0, 2), square(1, 0, 2)) == pytest.approx(1 / 3, rel=1e-5)

    def test_rotated_square_on_itself(self):
        # A square rotated 45 deg about its centre covers an octagon of area 8 (sqrt 2 - 1) of side 2 squares.
        inter = 8 * (math.sqrt(2) - 1)
        expected = inter / (8 - inter)
        assert iou(square(0, 0, 2), square(0, 0, 2, math.pi / 4)) == pytest.approx(expected, rel=1e-5)

    def test_contained(self):
        assert iou(square(0, 0, 4), square(0.5, 0.5, 2)) == pytest.approx(4 / 16)

    def test_degenerate_rectangle(self):
        assert iou(Grasp((0, 0), 0.0, 5, 0), square(0, 0, 2)) == 0.0


class TestAngles:
    @pytest.mark.parametrize("a", [-math.pi / 2, -1.0, 0.0, 1.0, math.pi / 2 - 1e-9])
    def test_wrap_range(self, a):
        w = wrap_angle(a)
        assert -math.pi / 2 <= w < math.pi / 2
        assert angle_difference(w, a) == pytest.approx(0.0, abs=1e-9)

    def test_wrap_plus_90_is_minus_90(self):
        assert wrap_angle(math.pi / 2) == pytest.approx(-math.pi / 2)

    def test_difference_across_plus_minus_90(self):
        assert angle_difference(math.radians(89), math.radians(-89)) == pytest.approx(math.radians(2))

    def test_opposite_directions_are_the_same_grasp(self):
        assert angle_difference(0.3, 0.3 + math.pi) == pytest.approx(0.0, abs=1e-12)

    def test_metric_across_wraparound(self):
        truth = [Grasp((50, 50), math.radians(88), 40, 20)]
        assert grasp_matches(Grasp((50, 50), math.radians(-88), 40, 20), truth)
        assert not grasp_matches(Grasp((50, 50), math.radians(50), 40, 20), truth)

    def test_metric_needs_overlap(self):
        truth = [Grasp((50, 50), 0.0, 40, 20)]
        assert not grasp_matches(Grasp((150, 50), 0.0, 40, 20), truth)


class TestRectangles:
    def test_corner_order_follows_opening(self):
        g = Grasp((10, 20), 0.0, 8, 4)
        c = g.corners()
        assert np.allclose(c[1] - c[0], [8, 0])
        assert np.allclose(c[2] - c[1], [0, 4])

    @pytest.mark.parametrize("angle", [-1.5, -0.7, 0.0, 0.4, 1.2])
    def test_grasp_corners_round_trip(self, angle):
        g = Grasp((30.5, 12.25), angle, 17.0, 6.5, 0.7)
        back = Grasp.from_corners(g.corners(), g.quality)
        assert back.center == pytest.approx(g.center)
        assert back.width == pytest.approx(g.width)
        assert back.jaw_size == pytest.approx(g.jaw_size)
        assert angle_difference(back.angle, g.angle) == pytest.approx(0.0, abs=1e-9)

    def test_cornell_rectangle_round_trip(self):
        corners = np.array([[253, 319.7], [309, 324], [307, 350], [251, 345.7]])
        g = Grasp.from_corners(corners)
        assert np.allclose(Grasp.from_corners(g.corners()).corners(), g.corners())
        assert iou(g, Grasp.from_corners(corners[[1, 2, 3, 0]])) > 0.99  # same rectangle, other first edge

    def test_transform_scales_rotates_and_flips(self):
        g = Grasp((10, 0), 0.0, 4, 2)
        rot90 = np.array([[0, -2, 0], [2, 0, 0]], dtype=float)  # 90 deg and x2
        (t,) = transform_grasps([g], rot90)
        assert t.center == pytest.approx((0, 20))
        assert t.width == pytest.approx(8)
        assert angle_difference(t.angle, math.pi / 2) == pytest.approx(0, abs=1e-9)
        (f,) = transform_grasps([Grasp((0, 0), 0.3, 4, 2)], np.array([[-1, 0, 0], [0, 1, 0]], dtype=float))
        assert angle_difference(f.angle, -0.3) == pytest.approx(0, abs=1e-9)


class TestEncodeDecode:
    def test_two_objects_get_two_grasps(self):
        truth = [Grasp((50, 60), 0.5, 30, 12), Grasp((160, 150), -1.0, 40, 12)]
        maps = encode_targets(truth, 224, 150.0)
        found = decode(*maps, width_scale=150.0, jaw_size=12, params=DecodeParams(top_k=5, min_quality=0.5))
        assert len(found) == 2
        for t in truth:
            assert grasp_matches(min(found, key=lambda g: math.dist(g.center, t.center)), [t])

    def test_peaked_quality_is_highest_at_the_centre_and_flat_is_not(self):
        g = Grasp((32, 32), 0.3, 60, 18)
        q, *_ = encode_targets([g], 64, 150.0, peaked=True)
        assert q[32, 32] == pytest.approx(1.0) and q.max() == q[32, 32]
        assert 0 < q[32 + 8, 32 - 3] < 0.5  # near the jaw's end: still a grasp, but a worse centre
        flat, *_ = encode_targets([g], 64, 150.0)
        assert set(np.unique(flat)) == {0.0, 1.0} and (flat > 0).sum() == (q > 0).sum()

    def test_overlapping_rectangles_keep_the_more_central_ones_angle(self):
        # Drawn second, the off-centre rectangle must not overwrite the angle at the first's centre.
        first, second = Grasp((30, 32), 0.0, 60, 20), Grasp((34, 32), math.pi / 2, 60, 20)
        _, cos2, _, _ = encode_targets([first, second], 64, 150.0, peaked=True)
        assert cos2[32, 30] == pytest.approx(1.0) and cos2[32, 34] == pytest.approx(-1.0)
        _, flat_cos2, _, _ = encode_targets([first, second], 64, 150.0)
        assert flat_cos2[32, 30] == pytest.approx(1.0) and flat_cos2[32, 34] == pytest.approx(-1.0)
        narrow = Grasp((36, 32), 0.0, 15, 20)  # a narrow label drawn over a wide one's centre region
        _, _, _, w = encode_targets([Grasp((32, 32), 0.0, 90, 20), narrow], 64, 150.0)
        assert w[32, 32] == pytest.approx(90 / 150) and w[32, 36] == pytest.approx(15 / 150)

    def test_angle_agreement_moves_the_peak_off_torn_angles(self):
        """A plateau of quality 1 over two crossing labels: the peak goes where one angle holds."""
        q = np.zeros((64, 64), np.float32)
        q[20:44, 10:54] = 1.0
        angle = np.zeros_like(q)
        rng = np.random.default_rng(0)
        angle[:, :32] = rng.choice([0.0, math.pi / 2], size=(64, 32))  # two labels' angles, interleaved
        cos2, sin2, width = np.cos(2 * angle), np.sin(2 * angle), np.full_like(q, 0.2)
        kw = dict(width_scale=100.0, jaw_size=5.0)
        (agreed,) = decode(q, cos2, sin2, width, **kw, params=DecodeParams(angle_agreement=1.0))
        (plain,) = decode(q, cos2, sin2, width, **kw, params=DecodeParams(angle_agreement=0.0))
        assert plain.center[0] < 30, plain.center  # without: the plateau's first pixel, in the torn part
        assert agreed.center[0] > 36, agreed.center
        assert agreed.angle == pytest.approx(0.0, abs=1e-3)

    def test_min_quality_filters_everything(self):
        maps = encode_targets([], 64, 150.0)
        assert decode(*maps, width_scale=150.0, jaw_size=5, params=DecodeParams(min_quality=0.1)) == []

    def test_width_saturates_at_scale(self):
        _, _, _, width = encode_targets([Grasp((32, 32), 0.0, 400, 20)], 64, 150.0)
        assert width.max() == 1.0

    @pytest.mark.data
    def test_ground_truth_round_trip_on_real_cornell(self, cornell_scenes):
        """Encoding each scene's rectangles and decoding them back passes the metric on >= 99 %."""
        spec = InputSpec()
        from models.modelinfo import ModelInfo

        info = ModelInfo(spec=spec, jaw_fraction=0.05)
        passed = 0
        for s in cornell_scenes:
            prepared = prepare_view(s.rgb, s.depth, spec).prepared
            maps = encode_targets(transform_grasps(s.grasps, prepared.to_input), spec.size, spec.width_scale)
            best = grasps_from_maps(maps, prepared, info, s.depth.shape, DecodeParams()).grasps[0]
            passed += grasp_matches(best, s.grasps)
        assert passed / len(cornell_scenes) >= 0.99, f"{passed}/{len(cornell_scenes)}"
