"""What the network is shown: the object view for one object, the whole table for things apart."""

import numpy as np
import pytest

from models.pipeline import prepare_view
from models.preprocess import InputSpec
from models.views import (
    ClutterView,
    ObjectView,
    TableView,
    plan_from_depth,
    plan_view,
    refine_with_colour,
    table_plan,
    view_named,
)
from tests.frames import Thing, tabletop

SPEC = InputSpec()


def test_one_object_is_planned_exactly_as_the_object_view():
    scene = tabletop([Thing((330, 250), (60, 40))])
    served = plan_view(scene.depth, SPEC, ClutterView(), rgb=scene.rgb)
    alone = plan_view(scene.depth, SPEC, ObjectView())
    assert served == alone and served.source == "object" and served.shape == (224, 224)


def test_objects_apart_are_shown_as_the_whole_table_at_the_object_views_scale():
    scene = tabletop([Thing((120, 150), (50, 40)), Thing((520, 170), (40, 60)), Thing((330, 400), (60, 40))])
    plan = plan_view(scene.depth, SPEC, ClutterView(), rgb=scene.rgb)
    assert plan.source == "table" and plan.roi == (0, 0, 640, 480)
    assert plan.shape == (272, 360) and all(side % 8 == 0 for side in plan.shape)
    scale = plan.to_input[0, 0]
    assert scale == pytest.approx(224 * 1.2 / 480)  # the object view's 0.56 input px per frame px
    corners = np.array([[0, 0, 1], [640, 480, 1]]) @ plan.to_input.T
    assert (corners >= 0).all() and (corners[1] <= [360, 272]).all()  # the whole frame is in the input
    assert prepare_view(scene.rgb, scene.depth, SPEC, ClutterView()).prepared.tensor.shape == (4, 272, 360)


def test_a_flat_thing_only_its_colour_shows_brings_the_table_view():
    """Depth sees one box; the dark flat thing (sunglasses lie under 1.5 cm) lies far outside its square."""
    scene = tabletop([Thing((420, 260), (60, 40)), Thing((60, 420), (50, 20), height_m=0.0, colour=(30, 30, 30))])
    by_depth, seen = plan_from_depth(scene.depth, SPEC, ClutterView())
    assert by_depth.source == "object"
    assert refine_with_colour(by_depth, seen, scene.rgb, ClutterView(), SPEC).source == "table"


def test_a_request_roi_wins_and_views_have_names():
    scene = tabletop([Thing((330, 250), (60, 40))])
    assert plan_view(scene.depth, SPEC, ClutterView(), roi=(100, 100, 200, 150)).source == "roi"
    assert plan_view(scene.depth, SPEC, None).roi == (80, 0, 480, 480)
    assert view_named("clutter", any_size=False) == ObjectView()  # a 224-only file cannot take the table
    assert isinstance(view_named("table"), TableView) and view_named("frame") is None
    with pytest.raises(ValueError, match="any input size"):
        view_named("table", any_size=False)


def test_the_table_view_of_a_tall_frame_keeps_the_trained_scale():
    plan = table_plan((720, 1280), 224, TableView())
    assert plan.shape == (272, 480) and plan.to_input[0, 0] == pytest.approx(224 * 1.2 / 720)
