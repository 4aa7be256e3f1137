"""Which ROS 2 topics goatd's telemetry becomes, and the translation of one goatd sample into their messages: the
one table the bridge publishes and the recorder's MCAP channels follow, so a topic is the same live and recorded.

=================  =====================================  ==============  ==========
topic              type                                   from            rate
=================  =====================================  ==============  ==========
``odom``           nav_msgs/msg/Odometry                  state           every tick
``frame_points``   visualization_msgs/msg/MarkerArray     state           every tick
``imu``            sensor_msgs/msg/Imu                    sensors         every tick
``joint_states``   sensor_msgs/msg/JointState             sensors         every tick
``/diagnostics``   diagnostic_msgs/msg/DiagnosticArray    diag (+ state)  1 Hz
``mocap_markers``  visualization_msgs/msg/MarkerArray     mocap           its rate
=================  =====================================  ==============  ==========

``mocap_markers`` carries the truth where there is one (the simulator's motion capture, ``goatd.mocap/1``).

Relative topics are under the robot's namespace (``/goat_01/odom``); ``/diagnostics`` is global, as the
diagnostic aggregator expects.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from goatd.ros import convert
from goatd.ros.names import DEFAULT_QOS, SENSOR_QOS, Qos
from goatd.ros.types import DIAGNOSTIC_ARRAY, IMU, JOINT_STATE, MARKER_ARRAY, ODOMETRY, Types

ROS_TOPICS: Final[tuple[tuple[str, str, Qos], ...]] = (
    ("odom", ODOMETRY, SENSOR_QOS),
    ("frame_points", MARKER_ARRAY, SENSOR_QOS),
    ("imu", IMU, SENSOR_QOS),
    ("joint_states", JOINT_STATE, SENSOR_QOS),
    ("/diagnostics", DIAGNOSTIC_ARRAY, DEFAULT_QOS),
    ("mocap_markers", MARKER_ARRAY, SENSOR_QOS),
)
"""(topic, type, QoS) of every topic published."""
TYPE_OF: Final = {topic: typename for topic, typename, _ in ROS_TOPICS}


class Translator:
    """goatd samples in, ROS messages out. Keeps the latest ``state``'s faults for the next ``diagnostics``."""

    def __init__(self, types: Types, namespace: str, robot_id: str, wheel_radius_m: float) -> None:
        self.types, self.namespace, self.robot_id = types, namespace, robot_id
        self.wheel_radius_m = wheel_radius_m
        self.faults: list[str] = []

    def messages(self, topic: str, data: Mapping[str, Any]) -> list[tuple[str, Any]]:
        """(ROS topic, message) for each message one goatd sample of ``topic`` makes; none for other topics."""
        t, ns = self.types, self.namespace
        if topic == "state":
            faults = data.get("faults")
            self.faults = [str(f) for f in faults] if isinstance(faults, list) else []
            return [("odom", convert.odometry(t, data, ns)), ("frame_points", convert.frame_points(t, data, ns))]
        if topic == "sensors":
            return [
                ("imu", convert.imu(t, data, ns)),
                ("joint_states", convert.joint_state(t, data, self.wheel_radius_m)),
            ]
        if topic == "diag":
            return [("/diagnostics", convert.diagnostics(t, data, self.faults, self.robot_id))]
        if topic == "mocap":
            return [("mocap_markers", convert.mocap_markers(t, data, ns))]
        return []

    def full_name(self, topic: str) -> str:
        return topic if topic.startswith("/") else f"{self.namespace}/{topic}"
