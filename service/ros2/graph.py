"""The bridge as a node of the ROS graph: what ``ros_discovery_info`` says about its participant.

DDS discovery shows a ROS tool the bridge's participant and endpoints, but not which node owns
them: every ROS 2 rmw publishes ``rmw_dds_common/msg/ParticipantEntitiesInfo`` on the DDS topic
``ros_discovery_info`` (no ``rt/`` prefix), reliable, transient-local, keep-last 1, and
``ros2 node list`` lists the nodes named there. The participant's ``gid`` and each endpoint's are
its DDS GUID (16 octets), zero-padded to Humble's 24. Its participant carries the user data
``enclave=/;`` as rmw_cyclonedds_cpp's does.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable

from cyclonedds.core import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.util import duration

from service.ros2.discovery import GID_OCTETS
from service.ros2.messages import graph_types

__all__ = [
    "DISCOVERY_TOPIC",
    "GRAPH_QOS",
    "NODE_NAME",
    "NODE_NAMESPACE",
    "PARTICIPANT_QOS",
    "participant_entities",
]

DISCOVERY_TOPIC = "ros_discovery_info"
NODE_NAME = "grasp_ros2"
NODE_NAMESPACE = "/"
GRAPH_QOS = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(1),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)
PARTICIPANT_QOS = Qos(Policy.Userdata(b"enclave=/;"))


def _gid(guid: uuid.UUID, octets: int, cls: type[IdlStruct]) -> IdlStruct:
    return cls(guid.bytes.ljust(octets, b"\0"))


def participant_entities(
    distro: str, participant: uuid.UUID, readers: Iterable[uuid.UUID], writers: Iterable[uuid.UUID]
) -> IdlStruct:
    """The message naming the bridge's one node and its endpoints, in ``distro``'s Gid layout."""
    octets = GID_OCTETS[distro]
    types = graph_types(octets)
    node = types.node(
        node_namespace=NODE_NAMESPACE,
        node_name=NODE_NAME,
        reader_gid_seq=[_gid(g, octets, types.gid) for g in readers],
        writer_gid_seq=[_gid(g, octets, types.gid) for g in writers],
    )
    return types.participant(gid=_gid(participant, octets, types.gid), node_entities_info_seq=[node])
