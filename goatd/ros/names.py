"""ROS 2 names for goatd and rmw_zenoh's key expressions and liveliness tokens (ros2/rmw_zenoh docs/design.md).

* data: ``<domain>/<topic without its leading slash>/<DDS type name>/<type hash>``, e.g.
  ``0/goat_01/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported`` (Humble) or ``.../RIHS01_<sha256>``
  (Jazzy);
* liveliness: ``@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>`` and,
  for a publisher (``MP``) or subscription (``MS``), ``/<topic>/<DDS type name>/<type hash>/<QoS>`` after it.
  In a token ``/`` inside a name becomes ``%`` and an empty name is ``%``; these tokens are what ``ros2 topic
  list`` and ``ros2 node list`` see.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final

from goatd.ros import RosError

DISTROS: Final = ("humble", "jazzy")
"""The ROS 2 distributions goatd's topics can be spoken for (goatd.ros.types)."""
ADMIN_SPACE: Final = "@ros2_lv"
HUMBLE_HASH: Final = "TypeHashNotSupported"
"""What rmw_zenoh on Humble puts where later distributions put the type hash."""

_TOKEN_ILLEGAL = re.compile(r"[^A-Za-z0-9_]")


def namespace_for(robot_id: str) -> str:
    """A legal ROS namespace for a robot id: ``goat-01`` -> ``/goat_01``. ROS names allow letters, digits and
    single underscores, and a name may not start with a digit (``01`` -> ``/r_01``)."""
    token = re.sub(r"_+", "_", _TOKEN_ILLEGAL.sub("_", robot_id)).strip("_")
    if not token:
        raise RosError(f"robot id {robot_id!r} leaves nothing for a ROS namespace")
    if token[0].isdigit():
        token = f"r_{token}"
    return f"/{token}"


def check_namespace(namespace: str) -> str:
    """``namespace`` if it is an absolute ROS namespace (``/a/b``), else RosError."""
    if not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", namespace) or "__" in namespace:
        raise RosError(f"namespace {namespace!r}: expected an absolute ROS name like /goat_01")
    return namespace


def dds_type(typename: str) -> str:
    """rosbags' ``nav_msgs/msg/Odometry`` as DDS and rmw_zenoh spell it: ``nav_msgs::msg::dds_::Odometry_``."""
    package, kind, name = typename.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def mangle(name: str) -> str:
    """A name inside a liveliness token: ``/`` -> ``%``, empty -> ``%``."""
    return name.replace("/", "%") if name else "%"


@dataclass(frozen=True, slots=True)
class Qos:
    """The QoS rmw_zenoh writes into a liveliness token. ``reliable``: RELIABLE (1) or BEST_EFFORT (2);
    volatile durability and KEEP_LAST history, the defaults, are written as rmw_zenoh writes defaults: empty."""

    reliable: bool = True
    depth: int = 10

    def keyexpr(self) -> str:
        """``<reliability>:<durability>:<history>,<depth>:<deadline>:<lifespan>:<liveliness>``, defaults empty."""
        reliability = "" if self.reliable else "2"
        return f"{reliability}::,{self.depth}:,:,:,,"


SENSOR_QOS: Final = Qos(reliable=False, depth=5)
"""Per-tick telemetry, as ROS's sensor-data profile: best effort, so a slow reader loses samples, not the robot."""
DEFAULT_QOS: Final = Qos()


@dataclass(frozen=True, slots=True)
class Graph:
    """One ROS 2 node's place in the graph: domain, the Zenoh session id it lives in, namespace and node name."""

    domain_id: int
    session_id: str
    """The Zenoh session's id in hex, as ``str(session.info.zid())`` gives it."""
    namespace: str
    node: str
    node_id: int = 0

    def topic(self, name: str) -> str:
        """The fully qualified name of ``name``: relative names go under the namespace, absolute ones stay."""
        return name if name.startswith("/") else f"{self.namespace}/{name}"

    def data_key(self, topic: str, typename: str, type_hash: str) -> str:
        return f"{self.domain_id}/{self.topic(topic).lstrip('/')}/{dds_type(typename)}/{type_hash}"

    def node_token(self) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.session_id}/{self.node_id}/{self.node_id}/NN/%/"
            f"{mangle(self.namespace)}/{self.node}"
        )

    def entity_token(
        self, kind: str, entity_id: int, topic: str, *, typename: str, type_hash: str, qos: Qos = DEFAULT_QOS
    ) -> str:
        """``kind``: ``MP`` (publisher) or ``MS`` (subscription)."""
        if kind not in ("MP", "MS"):
            raise RosError(f"entity kind {kind!r}: expected MP or MS")
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.session_id}/{self.node_id}/{entity_id}/{kind}/%/"
            f"{mangle(self.namespace)}/{self.node}/{mangle(self.topic(topic))}/{dds_type(typename)}/{type_hash}/"
            f"{qos.keyexpr()}"
        )
