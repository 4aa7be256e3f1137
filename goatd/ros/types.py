"""The ROS 2 message types goatd speaks, from rosbags' typestores: CDR both ways, type hashes, ``ros2msg`` schemas.

``distro`` is the ROS 2 distribution of the graph goatd joins: ``humble`` (the GOAT team's stack, rmw_zenoh
without type hashes) or ``jazzy`` (RIHS01 hashes, REP 2011). The messages used here are the same in both.
"""

from __future__ import annotations

import functools
from typing import Any, Final

from rosbags.typesys import Stores, get_typestore

from goatd.ros import RosError
from goatd.ros.names import DISTROS, HUMBLE_HASH

_STORES: Final = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}

ODOMETRY: Final = "nav_msgs/msg/Odometry"
IMU: Final = "sensor_msgs/msg/Imu"
JOINT_STATE: Final = "sensor_msgs/msg/JointState"
MARKER_ARRAY: Final = "visualization_msgs/msg/MarkerArray"
DIAGNOSTIC_ARRAY: Final = "diagnostic_msgs/msg/DiagnosticArray"
TWIST: Final = "geometry_msgs/msg/Twist"


class Types:
    """One distribution's typestore: ``msg(typename, **fields)`` builds a message, ``cdr`` / ``from_cdr`` are the
    wire bytes (little-endian CDR with its encapsulation header), ``type_hash`` what rmw_zenoh keys carry,
    ``schema`` the ``ros2msg`` text an MCAP channel or a Foxglove channel carries."""

    def __init__(self, distro: str) -> None:
        if distro not in _STORES:
            raise RosError(f"distro {distro!r}: expected one of {', '.join(DISTROS)}")
        self.distro = distro
        self.store = get_typestore(_STORES[distro])

    def msg(self, typename: str, **fields: Any) -> Any:
        return self.store.types[typename](**fields)

    def cls(self, typename: str) -> Any:
        return self.store.types[typename]

    def cdr(self, message: Any) -> bytes:
        return bytes(self.store.serialize_cdr(message, message.__msgtype__))

    def from_cdr(self, data: bytes, typename: str) -> Any:
        return self.store.deserialize_cdr(data, typename)

    @functools.cache  # noqa: B019 -- one Types per distribution, alive for the process
    def type_hash(self, typename: str) -> str:
        return HUMBLE_HASH if self.distro == "humble" else str(self.store.hash_rihs01(typename))

    @functools.cache  # noqa: B019 -- as above
    def schema(self, typename: str) -> str:
        return str(self.store.generate_msgdef(typename, ros_version=2)[0])


@functools.cache
def types(distro: str) -> Types:
    """The :class:`Types` of ``distro``, built once (a typestore takes ~0.1 s)."""
    return Types(distro)
