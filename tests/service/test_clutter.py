"""Several objects apart, through a real server: the whole table is seen, one grasp per object first.

The frame is made here (three boxes on a tilted table), so these run on any clone.
"""

import httpx
import numpy as np
import pytest

from models.geometry import Grasp, grasp_matches
from service.client import GraspClient
from service.imageio import encode_depth, encode_rgb
from tests.conftest import DEFAULT_ONNX, require
from tests.frames import Thing, tabletop
from tests.service.conftest import run_server

pytestmark = pytest.mark.slow

THINGS = [Thing((120, 150), (50, 30)), Thing((520, 170), (30, 60)), Thing((330, 400), (60, 30))]


@pytest.fixture(scope="module")
def shipped_server(tmp_path_factory):
    with run_server(require(DEFAULT_ONNX), tmp_path_factory.mktemp("clutter")) as s:
        yield s


def _files(scene) -> dict:
    return {
        "rgb": ("rgb.png", encode_rgb(scene.rgb), "image/png"),
        "depth": ("depth.png", encode_depth(scene.depth, "png"), "image/png"),
    }


def test_three_objects_apart_get_one_grasp_each_with_their_boxes(shipped_server):
    scene = tabletop(THINGS)
    r = httpx.post(f"{shipped_server.url}/detect", files=_files(scene), data={"top_k": "3"}, timeout=30)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["view"] == {"source": "table", "roi": [0, 0, 640, 480]}
    grasps = body["grasps"]
    assert [g["object"] for g in grasps] == [0, 1, 2]
    for g in grasps:
        x, y, w, h = g["object_box"]
        assert x <= g["center"][0] <= x + w and y <= g["center"][1] <= y + h
    hit = [[grasp_matches(Grasp.from_corners(np.array(g["corners"])), [t]) for t in scene.grasps] for g in grasps]
    assert sorted(row.index(True) for row in hit) == [0, 1, 2]  # each box grasped once, correctly


def test_one_object_is_answered_through_the_object_view(shipped_server):
    scene = tabletop(THINGS[:1])
    r = httpx.post(f"{shipped_server.url}/detect", files=_files(scene), data={"top_k": "2"}, timeout=30)
    body = r.json()
    assert body["view"]["source"] == "object" and body["grasps"][0]["object"] == 0
    assert grasp_matches(Grasp.from_corners(np.array(body["grasps"][0]["corners"])), scene.grasps)


def test_v2_and_the_client_carry_each_grasps_object(shipped_server):
    scene = tabletop(THINGS)
    mm = np.round(scene.depth * 1000).astype(np.uint16)
    with GraspClient(shipped_server.url) as c:
        answers = [c.detect(scene.rgb, mm, top_k=3, protocol=p) for p in ("v2", "multipart")]
    tensors, files = ([(g.object, g.object_box) for g in a.grasps] for a in answers)
    assert [k for k, _ in tensors] == [0, 1, 2] and all(len(box) == 4 for _, box in tensors)
    assert tensors == files  # the same objects and boxes whichever protocol carried the frame
