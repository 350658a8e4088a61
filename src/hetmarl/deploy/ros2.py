"""A robot's command as a ROS 2 ``geometry_msgs/msg/Twist``, published over zenoh as rmw_zenoh does.

A robot that runs ROS 2 with rmw_zenoh (``RMW_IMPLEMENTATION=rmw_zenoh_cpp``, Jazzy or later)
receives this like any ROS 2 message on its topic, with no ROS installation on the hetmarl side.
What a sample must be for rmw_zenoh to accept it, from its design document (docs/design.md of
ros2/rmw_zenoh) and its subscription code:

* key ``<domain_id>/<topic without its leading slash>/geometry_msgs::msg::dds_::Twist_/<type hash>``,
  the type hash being REP-2016's RIHS01 hash of the type description (rosbags computes it; it gives
  the design document's example hash for ``std_msgs/msg/String`` and the one ``ros2 topic info``
  reports for Twist);
* payload: the message in CDR with its 4-byte encapsulation header (rmw_zenoh serialises with
  ``serialize_encapsulation()``, as rosbags' ``serialize_cdr`` does);
* attachment (a sample without one is dropped): int64 sequence number, int64 source timestamp
  (ns since the Unix epoch), both little-endian, then the publisher GID as one length byte (16)
  and 16 bytes.

Not done: the liveliness token that makes the publisher appear in ``ros2 topic list`` (the
subscription receives without it). None of this was checked against a running ROS 2 here.
"""

from __future__ import annotations

import re
import struct
import time
import uuid

import numpy as np

from hetmarl.deploy.transport import Transport
from hetmarl.errors import HetmarlError

TWIST = "geometry_msgs/msg/Twist"
DDS_TWIST = "geometry_msgs::msg::dds_::Twist_"
GID_SIZE = 16
ATTACHMENT = struct.Struct("<qqB")  # sequence number, source timestamp, GID length; then the GID
TOPIC = re.compile(r"/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def typestore():
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise HetmarlError("--cmd-vel needs the deploy extra: pip install 'hetmarl[deploy]' (no module 'rosbags')") from None
    return get_typestore(Stores.ROS2_JAZZY)


def twist_key(topic: str, domain: int) -> str:
    """rmw_zenoh's key expression of a Twist topic (``/robot1/cmd_vel``, domain 0 -> ``0/robot1/cmd_vel/...``)."""
    if not TOPIC.fullmatch(topic) or topic.startswith("~"):
        raise HetmarlError(f"--cmd-vel {topic!r} is not a ROS 2 topic name (e.g. /cmd_vel or /robot1/cmd_vel)")
    if not 0 <= domain <= 232:  # ROS 2's range of domain ids
        raise HetmarlError(f"--ros-domain {domain} is out of range; ROS 2 domain ids are 0 to 232")
    return f"{domain}/{topic.strip('/')}/{DDS_TWIST}/{typestore().hash_rihs01(TWIST)}"


def twist_values(action: np.ndarray) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) from an action: its first two values, and a third if it has one."""
    a = [float(x) for x in action]
    return a[0], a[1] if len(a) > 1 else 0.0, a[2] if len(a) > 2 else 0.0


class TwistPublisher:
    """Publishes each action as a Twist on one topic; a zero Twist when closed, so the robot stops."""

    def __init__(self, transport: Transport, topic: str, domain: int = 0):
        self.transport, self.key = transport, twist_key(topic, domain)
        self.store = typestore()
        self.twist, self.vector = self.store.types[TWIST], self.store.types["geometry_msgs/msg/Vector3"]
        self.gid = uuid.uuid4().bytes  # any 16 bytes unique to this publisher
        self.sequence = 0

    def payload(self, linear_x: float, linear_y: float, angular_z: float) -> bytes:
        message = self.twist(linear=self.vector(x=linear_x, y=linear_y, z=0.0), angular=self.vector(x=0.0, y=0.0, z=angular_z))
        return bytes(self.store.serialize_cdr(message, TWIST))

    def attachment(self) -> bytes:
        self.sequence += 1  # rmw_zenoh's publishers count from 1
        return ATTACHMENT.pack(self.sequence, time.time_ns(), GID_SIZE) + self.gid

    def publish(self, action: np.ndarray) -> None:
        self.transport.publish(self.key, self.payload(*twist_values(action)), self.attachment())

    def close(self) -> None:
        self.transport.publish(self.key, self.payload(0.0, 0.0, 0.0), self.attachment())
