"""The bridge: goatd's JSON telemetry in, ROS 2 over rmw_zenoh and Foxglove out, the graph's ``cmd_vel`` back in.

Two Zenoh sessions, because they are two networks: goatd's (the config's ``zenoh:`` section, mutual TLS on the
robot, joined as ``goatd sub`` joins it) and the ROS 2 graph's (``bridge.ros_*``: rmw_zenoh's router on this
machine by default), under the namespace from ``robot.id`` (``goat-01`` -> ``/goat_01``).
The topics are goatd.ros.topics's table, plus ``cmd_vel`` (geometry_msgs/msg/Twist, subscribed) -> ``cmd/vel``.

Zenoh's callbacks only queue what arrives (bounded; a full queue drops and counts, per topic, never blocking
Zenoh's thread); one worker thread converts and publishes, so a slow conversion costs the bridge samples, never
the daemon a tick. ``cmd_vel`` is decoded on arrival and, when it is a Twist with finite numbers that goatd's
own parser accepts, put on ``cmd/vel``; anything else is counted and dropped (``diagnostics``' bridge status).
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from collections import Counter
from typing import Any, Final

import zenoh

from goatd.base import jsonsafe
from goatd.bridge.foxglove import FoxgloveServer
from goatd.daemon.commands import CommandRejected, parse, parse_velocity
from goatd.daemon.config import Config
from goatd.ros import convert
from goatd.ros.names import Graph, namespace_for
from goatd.ros.rmw import RosNode, RosPublisher
from goatd.ros.topics import ROS_TOPICS, Translator
from goatd.ros.types import TWIST, types
from goatd.zenoh_session import key

log = logging.getLogger("goatd.bridge")

GOATD_TOPICS: Final = ("state", "sensors", "diag", "mocap")
"""What the bridge hears from goatd; ``mocap`` is the simulator's truth (``mocap_markers``), when it runs."""
CMD_VEL: Final = "cmd_vel"
QUEUE_SIZE: Final = 2000
"""Samples waiting for the worker: 10 s of state and sensors at 100 Hz."""
_STOP: Final = object()


class Bridge:
    """:meth:`start` declares everything and starts the worker; :meth:`stop` takes it down in reverse. The
    sessions and the Foxglove server stay the caller's."""

    def __init__(
        self,
        cfg: Config,
        goatd_session: zenoh.Session,
        ros_session: zenoh.Session,
        foxglove_server: FoxgloveServer | None = None,
    ) -> None:
        self.cfg, self.robot = cfg, cfg.robot.id
        self.goatd, self.ros, self.foxglove = goatd_session, ros_session, foxglove_server
        self.types = types(cfg.bridge.distro)
        self.namespace = cfg.bridge.namespace or namespace_for(self.robot)
        self.graph = Graph(cfg.bridge.domain_id, str(ros_session.info.zid()), self.namespace, cfg.bridge.node)
        self.received: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        """goatd samples the worker could not convert: not a JSON object, or a conversion failed."""
        self.queue_full: Counter[str] = Counter()
        """goatd samples lost before the worker saw them (counted on Zenoh's threads, apart from ``dropped``)."""
        self.conversion_errors = 0
        self._warned = (0, 0)
        """(lost, rejected) at the last diagnostics: the bridge's status warns while they grow."""
        self.cmd_vel = {"forwarded": 0, "rejected": 0}
        self.last_rejection: str | None = None
        self.translator = Translator(self.types, self.namespace, self.robot, cfg.motors.wheels.radius_m)
        self._queue: queue.Queue[Any] = queue.Queue(QUEUE_SIZE)
        self._node: RosNode | None = None
        self._publishers: dict[str, RosPublisher] = {}
        self._subscribers: list[Any] = []
        self._worker: threading.Thread | None = None
        self._cmd_vel_key = key(self.robot, "cmd/vel")

    # --- set-up and teardown ---------------------------------------------------------------------------------

    def start(self) -> None:
        self._node = RosNode(self.ros, self.graph, self.types)
        for topic, typename, qos in ROS_TOPICS:
            self._publishers[topic] = self._node.publisher(topic, typename, qos)
        if self.cfg.bridge.forward_cmd_vel:
            self._node.subscription(CMD_VEL, TWIST, self._on_cmd_vel)
        if self.foxglove is not None:
            # Every channel now, so that a client connecting before the first sample still sees them all.
            for topic, publisher in self._publishers.items():
                self.foxglove.ros_channel(self.graph.topic(topic), publisher.typename, self.types)
            for topic in GOATD_TOPICS:
                self.foxglove.json_channel(self._json_topic(topic))
        self._worker = threading.Thread(target=self._work, name="goatd-bridge", daemon=True)
        self._worker.start()
        for topic in GOATD_TOPICS:
            self._subscribers.append(self.goatd.declare_subscriber(key(self.robot, topic), self._receiver(topic)))

    def stop(self) -> None:
        for subscriber in reversed(self._subscribers):
            subscriber.undeclare()
        self._subscribers.clear()
        if self._worker is not None:
            # What is still queued is stale by now: discarded, not converted, so the stop is quick (systemd's
            # TimeoutStopSec), and not counted as lost (the bridge is leaving, the samples were never due).
            while True:
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    break
            self._queue.put_nowait(_STOP)
            self._worker.join(timeout=2.0)
            self._worker = None
        if self._node is not None:
            self._node.close()
            self._node = None

    def _json_topic(self, topic: str) -> str:
        """goatd's own topic as Foxglove sees it, named as goatd record names it in MCAP: /goat_01/goatd/state."""
        return f"{self.namespace}/goatd/{topic}"

    def keys(self) -> dict[str, str]:
        """ROS topic -> the rmw_zenoh key it is published on."""
        return {topic: pub.key for topic, pub in self._publishers.items()}

    def summary(self) -> dict[str, Any]:
        return {
            "received": dict(self.received),
            "published": dict(self.published),
            "dropped": dict(self.dropped + self.queue_full),
            "cmd_vel": dict(self.cmd_vel),
            "publish_errors": sum(p.errors for p in self._publishers.values()),
        }

    # --- goatd -> ROS ----------------------------------------------------------------------------------------

    def _receiver(self, topic: str) -> Any:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                self._queue.put_nowait((topic, sample.payload.to_bytes()))
            except queue.Full:
                self.queue_full[topic] += 1

        return on_sample

    def _work(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            topic, payload = item
            try:
                self._handle(topic, payload)
            except Exception:  # a bug in a conversion must cost one sample, not the bridge
                self.conversion_errors += 1
                if self.conversion_errors <= 10 or self.conversion_errors % 1000 == 0:
                    log.exception("converting a %s sample (%d failed so far)", topic, self.conversion_errors)
                self.dropped[topic] += 1

    def _handle(self, topic: str, payload: bytes) -> None:
        try:
            data = jsonsafe.loads(payload)
        except (UnicodeDecodeError, ValueError, RecursionError):
            data = None
        if not isinstance(data, dict):
            self.dropped[topic] += 1
            return
        self.received[topic] += 1
        if self.foxglove is not None:
            self.foxglove.json_channel(self._json_topic(topic)).log(payload, log_time=_ns(data.get("t")))
        for ros_topic, message in self.translator.messages(topic, data):
            if ros_topic == "/diagnostics":
                message.status.append(self._status())
            self._publish(ros_topic, message, data)

    def _publish(self, topic: str, message: Any, data: dict[str, Any]) -> None:
        publisher = self._publishers[topic]
        stamp = _ns(data.get("t"))
        cdr = publisher.publish(message, stamp)
        self.published[topic] += 1
        if self.foxglove is not None:
            channel = self.foxglove.ros_channel(self.graph.topic(topic), publisher.typename, self.types)
            channel.log(cdr, log_time=stamp)

    def _status(self) -> Any:
        status = self.types.cls("diagnostic_msgs/msg/DiagnosticStatus")
        lost = sum(self.dropped.values()) + sum(self.queue_full.values())
        growing = (lost, self.cmd_vel["rejected"]) != self._warned
        self._warned = (lost, self.cmd_vel["rejected"])
        return convert.diagnostic_status(
            self.types,
            status.WARN if growing else status.OK,
            "goatd: bridge",
            self.last_rejection or "ok",
            hardware_id=self.robot,
            values={
                "dropped": dict(self.dropped + self.queue_full),
                "cmd_vel_forwarded": self.cmd_vel["forwarded"],
                "cmd_vel_rejected": self.cmd_vel["rejected"],
            },
        )

    # --- ROS -> goatd ----------------------------------------------------------------------------------------

    def _on_cmd_vel(self, cdr: bytes) -> None:
        try:
            twist = self.types.from_cdr(cdr, TWIST)
            command = convert.velocity_command(twist)
            if not all(math.isfinite(v) for v in command.values()):
                raise CommandRejected(f"not finite: {command}")
            payload = json.dumps(command).encode()
            parse(parse_velocity, payload)
        except CommandRejected as exc:
            self._reject(str(exc))
            return
        except Exception as exc:  # whatever malformed CDR makes the decoder raise
            self._reject(f"not a geometry_msgs/Twist: {type(exc).__name__}")
            return
        try:
            self.goatd.put(self._cmd_vel_key, payload)
        except zenoh.ZError as exc:
            self._reject(f"cannot forward: {exc}")
            return
        self.cmd_vel["forwarded"] += 1

    def _reject(self, why: str) -> None:
        self.cmd_vel["rejected"] += 1
        if self.last_rejection is None or self.cmd_vel["rejected"] % 100 == 1:
            log.warning("cmd_vel dropped (%d so far): %s", self.cmd_vel["rejected"], why)
        self.last_rejection = why


def _ns(t_s: Any) -> int:
    """A message's Unix time in ns; now when it has none."""
    if isinstance(t_s, int | float) and not isinstance(t_s, bool) and math.isfinite(t_s) and t_s > 0:
        return int(t_s * 1e9)
    return time.time_ns()
