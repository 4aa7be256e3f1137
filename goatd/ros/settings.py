"""The ``bridge:`` configuration section: how ``goatd bridge`` joins the ROS 2 graph and serves Foxglove."""

from __future__ import annotations

import re
from dataclasses import dataclass

from goatd.base.schema import setting
from goatd.ros import RosError
from goatd.ros.names import DISTROS, check_namespace
from goatd.zenoh_session import ENDPOINT_PATTERN, ZenohSettings


@dataclass(frozen=True, slots=True)
class BridgeSettings:
    distro: str = setting(
        "humble",
        doc="ROS 2 distribution of the graph: humble (no type hashes) or jazzy (RIHS01 hashes)",
        choices=DISTROS,
    )
    domain_id: int = setting(0, doc="ROS_DOMAIN_ID of the graph (the first field of every rmw_zenoh key)", ge=0, le=232)
    namespace: str = setting("", doc="ROS namespace of the topics; empty: from robot.id (goat-01 -> /goat_01)")
    node: str = setting("goatd_bridge", doc="ROS node name the bridge appears as", pattern=r"[A-Za-z_][A-Za-z0-9_]*")
    ros_mode: str = setting("peer", doc="the ROS graph's Zenoh session: peer or client (rmw_zenoh: peer)",
                            choices=("peer", "client"))  # fmt: skip
    ros_connect: tuple[str, ...] = setting(
        ("tcp/localhost:7447",), doc="where the ROS graph's Zenoh session connects (rmw_zenoh's router by default)"
    )
    ros_listen: tuple[str, ...] = setting(
        ("tcp/127.0.0.1:0",), doc="where it listens for ROS peers (loopback, any port: peers on this machine)"
    )
    forward_cmd_vel: bool = setting(True, doc="forward the graph's cmd_vel (geometry_msgs/Twist) to cmd/vel")
    foxglove_host: str = setting("127.0.0.1", doc="address of the Foxglove WebSocket server (0.0.0.0: every interface)")
    foxglove_port: int | None = setting(
        8765, doc="its port (0: any free one); null: no Foxglove server", ge=0, le=65535
    )

    def problems(self) -> list[tuple[str, str]]:
        found = []
        if self.namespace:
            try:
                check_namespace(self.namespace)
            except RosError as exc:
                found.append(("namespace", str(exc)))
        for key in ("ros_connect", "ros_listen"):
            found += [(key, f"expected an endpoint like tcp/127.0.0.1:7447, found {e!r}") for e in getattr(self, key)
                      if not re.fullmatch(ENDPOINT_PATTERN, e)]  # fmt: skip
        return found

    def ros_session(self) -> ZenohSettings:
        """The Zenoh settings of the ROS graph's session: rmw_zenoh's, no scouting, no credentials (ROS 2's
        own security, SROS2, is not goatd's to configure)."""
        return ZenohSettings(
            mode=self.ros_mode, connect=self.ros_connect, listen=self.ros_listen, multicast_scouting=False
        )
