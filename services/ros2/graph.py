"""How rmw_zenoh names things on Zenoh, so that ROS 2 nodes and tools see velkin as a node.

The format is rmw_zenoh's (docs/design.md) from its Jazzy release on (0.2, the format its
later releases keep), which zenoh-ros2-sdk also follows:

- data: `<domain_id>/<topic without its leading />/<DDS type name>/<type hash>`, e.g.
  `0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e...`;
- graph: liveliness tokens `@ros2_lv/<domain_id>/<zenoh session id>/<node id>/<entity id>/<kind>/
  <enclave>/<node namespace>/<node name>[/<topic>/<type>/<type hash>/<QoS>]`, kind NN for a
  node, MP a publisher, MS a subscription; every `/` inside a name written `%`, an empty one `%`;
- each sample's attachment: its sequence number (int64), its source timestamp (int64, ns) and the
  publisher's 16-byte GID (its length, 16, as one byte, then the bytes), little-endian.
"""

from __future__ import annotations

import os
import secrets
import struct
from dataclasses import dataclass
from typing import Literal

ADMIN_SPACE = "@ros2_lv"
GID_BYTES = 16
#: The QoS of velkin's endpoints in the token's form: reliable, volatile, keep last 10 (ROS 2's
#: default), each field left empty where it is the default.
DEFAULT_QOS = "::,10:,:,:,,"
EntityKind = Literal["NN", "MP", "MS"]
#: A Humble publisher's type hash (rmw_zenoh before Jazzy computes none)
NO_TYPE_HASH = "TypeHashNotSupported"


MAX_DOMAIN_ID = 232  # ROS 2's range: 0 to 232


def default_domain_id() -> int:
    """ROS_DOMAIN_ID, as ROS 2 reads it: unset or empty is 0."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    try:
        return int(text) if text else 0
    except ValueError:
        return -1  # refused by check_domain_id, with the text


def check_domain_id(domain_id: int) -> None:
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        given = os.environ.get("ROS_DOMAIN_ID")
        raise ValueError(
            f"the ROS domain id must be 0 to {MAX_DOMAIN_ID}, not {domain_id}"
            + (f" (ROS_DOMAIN_ID={given!r})" if domain_id == -1 and given is not None else "")
        )


def mangle(name: str) -> str:
    """A name as one key segment: `/` becomes `%`; an empty name or `/` is `%`."""
    return "%" if name in ("", "/") else name.replace("/", "%")


def dds_type_name(ros_type: str) -> str:
    """`sensor_msgs/msg/JointState` as DDS names it: `sensor_msgs::msg::dds_::JointState_`."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def topic_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def subscription_key(domain_id: int, topic: str, ros_type: str) -> str:
    """The key a subscription listens on: any type hash (a Humble publisher has none), for
    `matches_type` to check."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/*"


def matches_type(key: str, type_hash: str) -> bool:
    """Whether a sample's key names the type of `type_hash`, or no hash (a Humble publisher)."""
    return key.rsplit("/", 1)[-1] in (type_hash, NO_TYPE_HASH)


@dataclass(frozen=True)
class Node:
    """A ROS 2 node on a Zenoh session."""

    domain_id: int
    session_id: str  # the Zenoh session's id
    name: str
    namespace: str = "/"
    node_id: int = 0
    enclave: str = ""

    def _prefix(self, entity_id: int, kind: EntityKind) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.session_id}/{self.node_id}/{entity_id}/"
            f"{kind}/{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}"
        )

    def token(self) -> str:
        """The node's own liveliness token."""
        return self._prefix(self.node_id, "NN")

    def same_name_pattern(self) -> str:
        """The tokens of any node of this name and namespace in the domain."""
        where = f"{mangle(self.namespace)}/{mangle(self.name)}"
        return f"{ADMIN_SPACE}/{self.domain_id}/*/*/*/NN/*/{where}"

    def endpoint_token(
        self,
        entity_id: int,
        kind: EntityKind,
        *,
        topic: str,
        ros_type: str,
        type_hash: str,
        qos: str = DEFAULT_QOS,
    ) -> str:
        """A publisher's (MP) or subscription's (MS) liveliness token."""
        return (
            f"{self._prefix(entity_id, kind)}/{mangle(topic)}/{dds_type_name(ros_type)}/"
            f"{type_hash}/{qos}"
        )


def new_gid() -> bytes:
    return secrets.token_bytes(GID_BYTES)


def attachment(sequence: int, timestamp_ns: int, gid: bytes) -> bytes:
    """A sample's rmw_zenoh attachment (see the module)."""
    return struct.pack("<qqB", sequence, timestamp_ns, len(gid)) + gid
