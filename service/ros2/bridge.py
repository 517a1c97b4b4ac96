"""`grasp ros2`: one DDS participant that answers camera frames on ROS 2 topics with grasps.

It subscribes to realsense2_camera's colour, aligned depth and camera-info topics, pairs colour
and depth by ``header.stamp``, and runs each pair through the same data plane as ``/detect``
(:func:`service.dataplane.detect_frame`: the limiter, the metrics, the budget), then publishes the
grasps as ``geometry_msgs/PoseArray`` and ``vision_msgs/Detection2DArray`` with the colour frame's
header. Only the newest pair waits: a pair that arrives while another waits replaces it (a robot
wants the grasps of the table as it is now, not a queue of old frames).

DDS details a ROS graph needs, each checked in ``tests/ros2``: topics ``rt/<name>``, ROS type names,
final structs in XCDR1 (``service/ros2/messages.py``); subscriptions best-effort keep-last 5 (they
match sensor-data and reliable publishers alike), publications reliable keep-last 10; type
information from peers is ignored (``Compatibility/IgnoreTypeInformation``), so endpoints match by
topic and type name as ROS's rmw does, whatever Cyclone version either side runs.

Reading happens on a thread of its own (a Cyclone WaitSet); detections run on the service's event
loop. A frame that cannot be used is counted (``grasp_ros2_frames_total{outcome}``) and logged,
never fatal.
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
from collections import Counter, OrderedDict
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos, ReadCondition, SampleState, WaitSet
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from service.dataplane import detect_frame, grasp_records
from service.detector import DetectRequest
from service.imageio import InputError
from service.limiter import Busy
from service.ros2.convert import FrameError, colour_array, depth_array, detections, intrinsics, poses
from service.ros2.messages import CameraInfo, Detection2DArray, Image, PoseArray
from service.state import ServiceState

__all__ = ["READER_QOS", "WRITER_QOS", "FramePairer", "Ros2Bridge", "Topics", "dds_topic", "ros2_bridge"]

log = logging.getLogger(__name__)

READER_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
WRITER_QOS = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.History.KeepLast(10),
    Policy.Durability.Volatile,
    Policy.DataRepresentation(use_cdrv0_representation=True),
)
# Vendor ids (RTI, OpenSplice, OpenDDS, Fast DDS, Cyclone DDS) whose type information is ignored.
IGNORED_TYPE_INFORMATION = "1.1,1.2,1.3,1.15,1.16"
# A 640 x 480 colour + depth pair is ~2 MB of UDP fragments: with the kernel's default 208 KiB
# receive buffer a best-effort frame loses fragments (and so the frame) in bursts. Asked for, not
# required: the kernel caps it at net.core.rmem_max (4 MiB here).
DOMAIN_CONFIG = (
    '<CycloneDDS><Domain id="any"><Compatibility>'
    f"<IgnoreTypeInformation>{IGNORED_TYPE_INFORMATION}</IgnoreTypeInformation>"
    '</Compatibility><Internal><SocketReceiveBufferSize min="default" max="16MiB"/></Internal>'
    "</Domain></CycloneDDS>"
)


def dds_topic(ros_name: str) -> str:
    """A ROS 2 topic name as its DDS topic: ``/camera/color/image_raw`` -> ``rt/camera/color/image_raw``."""
    return "rt/" + ros_name.lstrip("/")


@dataclass(frozen=True)
class Topics:
    """realsense2_camera's default topic names; remappable with ``grasp ros2``'s flags."""

    colour: str = "/camera/color/image_raw"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    info: str = "/camera/color/camera_info"
    grasps: str = "/grasps"
    detections: str = "/grasp_detections"


def _stamp(msg: Image) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


class FramePairer:
    """Colour and depth frames matched by stamp; each side keeps its newest ``keep`` unmatched ones.

    A frame pushed out unmatched is counted as unpaired (the other camera stream dropped its twin).
    """

    def __init__(self, keep: int = 5) -> None:
        self.keep = keep
        self._waiting: dict[str, OrderedDict[tuple[int, int], Image]] = {
            "colour": OrderedDict(),
            "depth": OrderedDict(),
        }
        self.unpaired = 0

    def add(self, side: str, msg: Image) -> tuple[Image, Image] | None:
        """``side`` is ``colour`` or ``depth``; the (colour, depth) pair once both of a stamp are in."""
        other = self._waiting["depth" if side == "colour" else "colour"]
        twin = other.pop(_stamp(msg), None)
        if twin is not None:
            return (msg, twin) if side == "colour" else (twin, msg)
        mine = self._waiting[side]
        mine[_stamp(msg)] = msg
        while len(mine) > self.keep:
            mine.popitem(last=False)
            self.unpaired += 1
        return None


class _Newest:
    """A one-slot mailbox between the reading thread and the event loop: a new pair replaces a waiting one."""

    def __init__(self) -> None:
        self._item: tuple[Image, Image] | None = None
        self._ready = asyncio.Event()
        self.replaced = 0

    def put(self, item: tuple[Image, Image]) -> None:  # on the event loop (call_soon_threadsafe)
        if self._item is not None:
            self.replaced += 1
        self._item = item
        self._ready.set()

    async def get(self) -> tuple[Image, Image]:
        await self._ready.wait()
        self._ready.clear()
        item, self._item = self._item, None
        return item  # type: ignore[return-value]


@dataclass(frozen=True)
class AnswerOptions:
    top_k: int = 5
    min_quality: float = 0.0


class Ros2Bridge:
    def __init__(
        self, state: ServiceState, topics: Topics, options: AnswerOptions, domain_id: int | None = None
    ) -> None:
        self.state = state
        self.topics = topics
        self.options = options
        self.domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
        self.pairer = FramePairer()
        self.counts: Counter[str] = Counter()
        self.camera_info: CameraInfo | None = None
        self._stop = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._newest: _Newest | None = None

    def _count(self, outcome: str, detail: str | None = None) -> None:
        self.counts[outcome] += 1
        self.state.metrics.ros2_frames.labels(outcome).inc()
        n = self.counts[outcome]
        if detail and (n == 1 or n % 100 == 0):  # the first of each kind, then every 100th
            log.warning("ros2: %s frame (%d so far): %s", outcome, n, detail)

    def _open(self) -> None:
        uri = os.environ.get("CYCLONEDDS_URI", "")
        self._domain = Domain(self.domain_id, f"{uri},{DOMAIN_CONFIG}" if uri else DOMAIN_CONFIG)
        self.participant = DomainParticipant(self.domain_id)
        p, t = self.participant, self.topics
        self.readers = {
            "colour": DataReader(p, Topic(p, dds_topic(t.colour), Image), qos=READER_QOS),
            "depth": DataReader(p, Topic(p, dds_topic(t.depth), Image), qos=READER_QOS),
            "info": DataReader(p, Topic(p, dds_topic(t.info), CameraInfo), qos=READER_QOS),
        }
        self.writers = {
            "grasps": DataWriter(p, Topic(p, dds_topic(t.grasps), PoseArray), qos=WRITER_QOS),
            "detections": DataWriter(p, Topic(p, dds_topic(t.detections), Detection2DArray), qos=WRITER_QOS),
        }

    def _read(self) -> None:
        """The reading thread: take what arrived, keep the newest camera info, pair the frames.

        It must outlive anything a peer sends: an error is counted and logged, and reading goes on.
        """
        waitset = WaitSet(self.participant)
        for reader in self.readers.values():
            waitset.attach(ReadCondition(reader, SampleState.Any))
        while not self._stop.is_set():
            waitset.wait(duration(milliseconds=200))
            try:
                self._take()
            except Exception:
                self._loop.call_soon_threadsafe(self._count, "error")
                log.exception("ros2: reading failed; reading on")

    def _take(self) -> None:
        # A writer that leaves or unregisters shows up as a sample without data (InvalidSample).
        for info in self.readers["info"].take(N=10):
            if isinstance(info, CameraInfo):
                self.camera_info = info
        for side in ("colour", "depth"):
            for msg in self.readers[side].take(N=10):
                if not isinstance(msg, Image):
                    continue
                before = self.pairer.unpaired
                pair = self.pairer.add(side, msg)
                for _ in range(self.pairer.unpaired - before):
                    self._loop.call_soon_threadsafe(
                        self._count, "unpaired", "no frame of the other stream had its stamp"
                    )
                if pair is not None:
                    self._loop.call_soon_threadsafe(self._newest.put, pair)

    async def _serve(self) -> None:
        replaced = 0
        while True:
            pair = await self._newest.get()
            for _ in range(self._newest.replaced - replaced):
                self._count("stale", "a newer frame arrived while it waited")
            replaced = self._newest.replaced
            try:
                await self._answer(*pair)
            except Exception:  # one bad frame never stops the bridge
                self._count("error")
                log.exception("ros2: a frame failed")

    async def _answer(self, colour_msg: Image, depth_msg: Image) -> None:
        state = self.state
        if not state.ready or state.engine is None:
            self._count("not_ready", state.not_ready_reason)
            return
        try:
            rgb = colour_array(colour_msg)
            depth, scale = depth_array(depth_msg)
        except FrameError as exc:
            self._count(exc.kind, str(exc))
            return
        if rgb.shape[:2] != depth.shape:
            self._count(
                "size", f"depth is {depth.shape[1]}x{depth.shape[0]} but colour is {rgb.shape[1]}x{rgb.shape[0]}"
            )
            return
        k = intrinsics(self.camera_info, depth.shape)
        req = DetectRequest(rgb, depth, scale, None, self.options.top_k, self.options.min_quality, k)
        try:
            det, _ = await detect_frame(state, state.engine, req, "ros2")
        except Busy as exc:
            self._count("busy", str(exc))
            return
        except InputError as exc:
            self._count("rejected", exc.message)
            return
        records = grasp_records(det, k)
        self.writers["grasps"].write(poses(records, colour_msg.header))
        self.writers["detections"].write(detections(records, colour_msg.header))
        self._count("answered")

    @asynccontextmanager
    async def running(self) -> AsyncIterator[Ros2Bridge]:
        """Open the participant, read on a thread, answer on this loop; close it all on exit."""
        self._loop = asyncio.get_running_loop()
        self._newest = _Newest()
        await asyncio.to_thread(self._open)
        reader = threading.Thread(target=self._read, name="ros2-read", daemon=True)
        reader.start()
        serving = asyncio.create_task(self._serve())
        log.info(
            "ros2: domain %d, reading %s, %s, %s; writing %s, %s",
            self.domain_id,
            self.topics.colour,
            self.topics.depth,
            self.topics.info,
            self.topics.grasps,
            self.topics.detections,
        )
        try:
            yield self
        finally:
            serving.cancel()
            self._stop.set()
            await asyncio.to_thread(reader.join, 2.0)


def ros2_bridge(topics: Topics, options: AnswerOptions, domain_id: int | None = None):
    """An attachment for :func:`service.app.create_app`: the bridge runs while the service does."""

    def attach(state: ServiceState):
        return Ros2Bridge(state, topics, options, domain_id).running()

    return attach
