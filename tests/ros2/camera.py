"""A ROS 2 camera driver and grasp consumer as they look on the wire: a DDS participant of our own.

Shared by the bridge's tests and the image smoke test (which talks to `grasp ros2` in a container).
"""

from __future__ import annotations

import time

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from service.ros2 import messages as m
from service.ros2.convert import image_message

K = (525.0, 525.0, 319.5, 239.5)


class Camera:
    """What a ROS camera driver and a grasp consumer look like on the wire: our own participant."""

    def __init__(self, domain: int) -> None:
        p = self.participant = DomainParticipant(domain)
        sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))  # rclcpp's sensor-data QoS
        self.colour = DataWriter(p, Topic(p, "rt/camera/color/image_raw", m.Image), qos=sensor)
        self.depth = DataWriter(p, Topic(p, "rt/camera/aligned_depth_to_color/image_raw", m.Image), qos=sensor)
        reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=200)), Policy.History.KeepLast(10))
        self.info = DataWriter(p, Topic(p, "rt/camera/color/camera_info", m.CameraInfo), qos=reliable)
        self.detections = DataReader(p, Topic(p, "rt/grasp_detections", m.Detection2DArray), qos=reliable)
        self.poses = DataReader(p, Topic(p, "rt/grasps", m.PoseArray), qos=reliable)
        deadline = time.monotonic() + 20
        endpoints = (self.colour, self.depth, self.info)
        while time.monotonic() < deadline and not (
            all(w.get_publication_matched_status().current_count for w in endpoints)
            and all(r.get_subscription_matched_status().current_count for r in (self.detections, self.poses))
        ):
            time.sleep(0.1)
        fx, fy, cx, cy = K
        info = m.CameraInfo(m.Header(m.Time(1, 0), "camera_color_optical_frame"), 480, 640, "plumb_bob", [],
                            [fx, 0, cx, 0, fy, cy, 0, 0, 1], [1.0, 0, 0, 0, 1, 0, 0, 0, 1], [0.0] * 12)  # fmt: skip
        self.info.write(info)
        time.sleep(0.3)

    def send(self, stamp: int, rgb: np.ndarray, depth: np.ndarray, colour_encoding: str = "rgb8") -> None:
        header = m.Header(m.Time(stamp, 500), "camera_color_optical_frame")
        pixels = rgb[..., ::-1] if colour_encoding == "bgr8" else rgb
        self.colour.write(image_message(pixels, colour_encoding, header))
        encoding = "32FC1" if depth.dtype == np.float32 else "16UC1"
        self.depth.write(image_message(depth, encoding, header))

    def answer(self, stamp: int, timeout_s: float = 30) -> tuple[m.Detection2DArray, m.PoseArray]:
        """The detections and poses answering the frame of ``stamp`` (AssertionError if none come)."""
        got: dict[str, object] = {}
        deadline = time.monotonic() + timeout_s
        while len(got) < 2 and time.monotonic() < deadline:
            for key, reader in (("d", self.detections), ("p", self.poses)):
                for msg in reader.take(N=10):
                    if msg.header.stamp.sec == stamp:
                        got[key] = msg
            time.sleep(0.05)
        assert len(got) == 2, f"no answer for stamp {stamp}"
        return got["d"], got["p"]
