"""`grasp ros2` end to end: a second process publishes camera frames as ROS 2 messages over DDS and
reads the grasps back; they must be what /detect answers for the same frames (same server process).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import httpx
import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra (cyclonedds) is not installed")


from service.launcher import free_port
from service.ros2 import messages as m
from service.ros2.convert import image_message
from tests.conftest import DEFAULT_ONNX, require
from tests.frames import Thing, tabletop
from tests.ros2.camera import Camera, K

pytestmark = pytest.mark.slow

TOP_K = 3


@dataclass
class Bridge:
    url: str
    proc: subprocess.Popen
    domain: int
    log: object

    def metric(self, outcome: str) -> float:
        for line in httpx.get(f"{self.url}/metrics").text.splitlines():
            if line.startswith(f'grasp_ros2_frames_total{{outcome="{outcome}"}}'):
                return float(line.split()[-1])
        return 0.0


@pytest.fixture(scope="module")
def bridge(tmp_path_factory) -> Iterator[Bridge]:
    domain = random.randint(100, 200)  # apart from any ROS graph (and other test runs) on this host
    port = free_port()
    log_path = tmp_path_factory.mktemp("ros2") / "bridge.log"
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "GRASP_PROVIDERS": "cpu"}
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "ros2", "--port", str(port), "--top-k", str(TOP_K),
             "--model", str(require(DEFAULT_ONNX))],
            env=env, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                break
        except httpx.TransportError:
            time.sleep(0.2)
    else:
        proc.terminate()
        raise RuntimeError(f"grasp ros2 did not get ready:\n{log_path.read_text()}")
    yield Bridge(url, proc, domain, log_path)
    proc.terminate()
    assert proc.wait(15) == 0, log_path.read_text()


def _detect(url: str, rgb: np.ndarray, depth: np.ndarray) -> list[dict]:
    colour = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()
    if depth.dtype == np.float32:
        files = {"rgb": colour, "depth": ("d.tiff", cv2.imencode(".tiff", depth)[1].tobytes(), "image/tiff")}
    else:
        files = {"rgb": colour, "depth": ("d.png", cv2.imencode(".png", depth)[1].tobytes(), "image/png")}
    fx, fy, cx, cy = K
    data = {"top_k": str(TOP_K), "fx": str(fx), "fy": str(fy), "cx": str(cx), "cy": str(cy)}
    r = httpx.post(f"{url}/detect", files=files, data=data, timeout=60)
    assert r.status_code == 200, r.text
    return r.json()["grasps"]


def _check_same(detections: m.Detection2DArray, poses: m.PoseArray, grasps: list[dict]) -> None:
    assert len(detections.detections) == len(poses.poses) == len(grasps) >= 1
    for d, pose, g in zip(detections.detections, poses.poses, grasps, strict=True):
        box = d.bbox
        assert (box.center.position.x, box.center.position.y) == pytest.approx(g["center"], abs=1e-6)
        assert box.center.theta == pytest.approx(g["angle"], abs=1e-9)
        assert (box.size_x, box.size_y) == pytest.approx((g["width"], g["jaw_size"]), abs=1e-6)
        hypothesis = d.results[0]
        assert hypothesis.hypothesis.score == pytest.approx(g["quality"], abs=1e-9)
        p = pose.position
        assert (p.x, p.y, p.z) == pytest.approx(g["position_m"], abs=1e-9)
        q = pose.orientation
        assert (q.x, q.y, q.z, q.w) == pytest.approx(g["orientation"], abs=1e-12)
        assert hypothesis.pose.pose == pose
        assert d.id == (f"object/{g['object']}" if "object" in g else "")
        assert d.header == detections.header == poses.header


def test_generated_frames_on_ros_topics_get_the_grasps_detect_gives(bridge):
    scene = tabletop([Thing((120, 150), (50, 30)), Thing((520, 170), (30, 60)), Thing((330, 400), (60, 30))])
    mm = np.round(scene.depth * 1000).astype(np.uint16)
    camera = Camera(bridge.domain)
    expected = _detect(bridge.url, scene.rgb, mm)
    assert [g["object"] for g in expected] == [0, 1, 2]
    for stamp, encoding in ((10, "rgb8"), (11, "bgr8")):
        camera.send(stamp, scene.rgb, mm, encoding)
        detections, poses = camera.answer(stamp)
        assert detections.header.stamp == m.Time(stamp, 500)
        assert detections.header.frame_id == "camera_color_optical_frame"
        _check_same(detections, poses, expected)


@pytest.mark.data
def test_real_cornell_frames_get_the_grasps_detect_gives(bridge, cornell_scenes):
    camera = Camera(bridge.domain)
    for stamp, scene in enumerate(cornell_scenes[::20], start=100):
        depth = np.nan_to_num(scene.depth, nan=0.0).astype(np.float32)  # 32FC1 metres, 0 = no reading
        camera.send(stamp, scene.rgb, depth)
        detections, poses = camera.answer(stamp)
        _check_same(detections, poses, _detect(bridge.url, scene.rgb, depth))
        time.sleep(0.2)  # one frame at a time: a newer pair would replace a waiting one


def test_frames_it_cannot_use_are_counted_and_the_next_good_one_is_answered(bridge):
    scene = tabletop([Thing((330, 250), (60, 30))])
    mm = np.round(scene.depth * 1000).astype(np.uint16)
    camera = Camera(bridge.domain)
    before = {k: bridge.metric(k) for k in ("encoding", "size", "unpaired")}
    sends = [  # one at a time, as a camera's frames come: a burst of megabytes would lose UDP fragments
        (camera.colour, image_message(scene.rgb[..., :2].copy(), "yuv422", m.Header(m.Time(200, 0), "cam"))),
        (camera.depth, image_message(mm, "16UC1", m.Header(m.Time(200, 0), "cam"))),  # an encoding it cannot read
        (camera.colour, image_message(scene.rgb, "rgb8", m.Header(m.Time(201, 0), "cam"))),
        (camera.depth, image_message(mm[:240, :320].copy(), "16UC1", m.Header(m.Time(201, 0), "cam"))),  # the size
        *((camera.colour, image_message(scene.rgb, "rgb8", m.Header(m.Time(t, 0), "cam"))) for t in range(202, 209)),
    ]  # the last seven: colour frames whose depth never comes, pushed out unpaired (it keeps five)
    for writer, message in sends:
        writer.write(message)
        time.sleep(0.15)
    time.sleep(1.0)
    camera.send(300, scene.rgb, mm)
    detections, _ = camera.answer(300)
    assert len(detections.detections) >= 1
    assert bridge.metric("encoding") == before["encoding"] + 1
    assert bridge.metric("size") == before["size"] + 1
    assert bridge.metric("unpaired") >= before["unpaired"] + 3
    assert bridge.proc.poll() is None  # still running
