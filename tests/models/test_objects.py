"""Grasps dealt over objects: each object's best first, the strongest peak of the view always first."""

import time

import numpy as np
import pytest

from models.geometry import DecodeParams, Grasp, smooth_maps
from models.objects import object_labels, rank_by_object


def _blob(q: np.ndarray, x: int, y: int, peak: float, sigma: float = 3.0) -> None:
    v, u = np.mgrid[0 : q.shape[0], 0 : q.shape[1]]
    np.maximum(q, peak * np.exp(-((u - x) ** 2 + (v - y) ** 2) / (2 * sigma**2)), out=q)


def _maps(q: np.ndarray):
    zeros = np.zeros_like(q)
    return q, np.ones_like(q), zeros, np.full_like(q, 0.3)


def _xs(grasps) -> list[int]:
    """Centres' x to the nearest 10 px (the peaks are placed on multiples of 10)."""
    return [round(g.center[0], -1) for g in grasps]


def _three_objects() -> np.ndarray:
    """Object A has two strong peaks 30 px apart; B and C one weaker peak each."""
    q = np.zeros((160, 240), np.float32)
    for x, y, peak in ((40, 80, 1.0), (70, 80, 0.97), (140, 40, 0.9), (200, 120, 0.8)):
        _blob(q, x, y, peak)
    q[74:87, 40:71] = np.maximum(q[74:87, 40:71], 0.7)  # A's two peaks lie on one object
    return q


def test_top_k_spreads_over_objects_before_a_second_grasp_on_any():
    q = _three_objects()
    params = DecodeParams(top_k=3)
    plain = rank_by_object(smooth_maps(*_maps(q), width_scale=100.0, params=params), None, 10.0, params).grasps
    assert _xs(plain) == [40, 70, 140]  # crowded: two of three on object A
    smoothed = smooth_maps(*_maps(q), width_scale=100.0, params=params)
    ranked = rank_by_object(smoothed, object_labels(None, smoothed.quality), 10.0, params)
    assert _xs(ranked.grasps) == [40, 140, 200]
    assert ranked.objects == [0, 1, 2] and len(ranked.boxes) == 3
    x0, _, x1, _ = ranked.boxes[0]
    assert x0 < 40 and x1 > 70  # A's box spans both of its peaks
    more = rank_by_object(smoothed, object_labels(None, smoothed.quality), 10.0, DecodeParams(top_k=4))
    assert _xs(more.grasps) == [40, 140, 200, 70] and more.objects[3] == 0


def test_the_first_grasp_is_the_strongest_peak_whatever_the_objects():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.random((120, 160)).astype(np.float32) ** 4
        heights = (rng.random((120, 160)) > 0.7).astype(np.float32) * 0.03
        smoothed = smooth_maps(*_maps(q), width_scale=100.0, params=DecodeParams())
        first = rank_by_object(smoothed, object_labels(heights, smoothed.quality), 10.0, DecodeParams(top_k=5))
        plain = rank_by_object(smooth_maps(*_maps(q), width_scale=100.0), None, 10.0, DecodeParams(top_k=1)).grasps
        assert first.grasps[0] == plain[0]


def test_standing_blobs_are_objects_even_where_quality_is_low():
    q = np.zeros((100, 100), np.float32)
    _blob(q, 30, 50, 0.3)
    _blob(q, 70, 50, 0.2)
    heights = np.zeros_like(q)
    heights[40:60, 20:40] = heights[40:60, 60:80] = 0.03
    smoothed = smooth_maps(*_maps(q), width_scale=100.0, params=DecodeParams())
    ranked = rank_by_object(smoothed, object_labels(heights, smoothed.quality), 10.0, DecodeParams(top_k=2))
    assert ranked.objects == [0, 1]
    touching = heights.copy()
    touching[:, :5] = 0.05  # a wall along the view's edge is surroundings, not an object
    assert object_labels(touching, np.zeros_like(q)).max() == 2


@pytest.mark.parametrize("shape", [(224, 224), (272, 360)])
def test_a_flat_map_does_not_stall_the_ranking(shape):
    q = np.full(shape, 0.5, np.float32)
    smoothed = smooth_maps(*_maps(q), width_scale=100.0, params=DecodeParams())
    t0 = time.perf_counter()
    ranked = rank_by_object(smoothed, object_labels(None, smoothed.quality), 10.0, DecodeParams(top_k=100))
    assert time.perf_counter() - t0 < 2.0 and 1 <= len(ranked.grasps) <= 100


def _tried(x: float, y: float, angle: float = 0.0) -> Grasp:
    return Grasp((x, y), angle, 1.0, 1.0)


def test_a_tried_grasp_is_not_answered_again_and_the_next_distinct_one_comes_dealt_over_objects():
    q = _three_objects()
    smoothed = smooth_maps(*_maps(q), width_scale=100.0, params=DecodeParams())  # every opening at angle 0
    labels = object_labels(None, smoothed.quality)
    params = DecodeParams(top_k=3)
    assert _xs(rank_by_object(smoothed, labels, 10.0, params).grasps) == [40, 140, 200]
    missed = rank_by_object(smoothed, labels, 10.0, params, exclude=[_tried(41, 79)])
    # A's best was tried: A's second peak is A's grasp now, and every object still gets one.
    assert _xs(missed.grasps) == [70, 140, 200] and missed.objects == [0, 1, 2]
    both = rank_by_object(smoothed, labels, 10.0, params, exclude=[_tried(40, 80), _tried(70, 80)])
    # Nothing left on A: B and C lead, and no grasp is within a jaw of a tried one.
    assert _xs(both.grasps)[:2] == [140, 200]
    assert all(min(abs(g.center[0] - 40), abs(g.center[0] - 70)) > 10 or g.center[1] != 80 for g in both.grasps)


def test_what_counts_as_the_same_grasp_again():
    """The rectangle metric's own notion: within 30 degrees and over 25 % IoU (openings 30 px, jaw 10 px)."""
    q = _three_objects()
    smoothed = smooth_maps(*_maps(q), width_scale=100.0, params=DecodeParams())
    labels = object_labels(None, smoothed.quality)
    params = DecodeParams(top_k=1)
    first = rank_by_object(smoothed, labels, 10.0, params).grasps[0]
    for other in (_tried(40, 80, np.pi / 2), _tried(40, 87), _tried(140, 40)):
        # turned across, moved across by most of a jaw (IoU 0.18), on another object: another grasp
        assert rank_by_object(smoothed, labels, 10.0, params, exclude=[other]).grasps[0] == first
    for same in (_tried(45, 86, 0.4), _tried(52, 80)):
        # a little off and turned by 23 degrees; slid 11 px along the opening (the fingers close on one line)
        assert rank_by_object(smoothed, labels, 10.0, params, exclude=[same]).grasps[0] != first
