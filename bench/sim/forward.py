"""Forwards a scenario's commands to the daemon over Zenoh, as an operator's teleoperation would send them.

``goat/<id>/cmd/vel`` carries {"lin": m/s, "yaw": rad/s} and is repeated every :data:`REPEAT_S` while held,
because the daemon stops the wheels when velocity commands stop coming; ``goat/<id>/cmd/morph`` carries
{"shape": name} or {"tendon": [left m, right m]} once per morph.
"""

from __future__ import annotations

import json

import zenoh

from bench.sim.play import Driver
from bench.sim.scenario import Drive
from goatd.zenoh_session import key

REPEAT_S = 0.1
"""Well inside the daemon's default 0.5 s command timeout."""


class ZenohDriver(Driver):
    def __init__(self, session: zenoh.Session, robot_id: str) -> None:
        self._vel = session.declare_publisher(
            key(robot_id, "cmd/vel"),
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        # Morphs are rare and must not be lost: they may block (briefly) rather than drop.
        self._morph = session.declare_publisher(key(robot_id, "cmd/morph"), encoding=zenoh.Encoding.APPLICATION_JSON)
        self._command: Drive | None = None
        self._last_sent_s = -float("inf")
        self.sent = 0

    def drive(self, command: Drive) -> None:
        self._command = command
        self._last_sent_s = -float("inf")

    def morph(self, tendon_m: tuple[float, float], shape: str | None) -> None:
        message = {"shape": shape} if shape is not None else {"tendon": list(tendon_m)}
        self._morph.put(json.dumps(message))
        self.sent += 1

    def tick(self, run_time_s: float) -> None:
        if self._command is None or run_time_s - self._last_sent_s < REPEAT_S:
            return
        self._vel.put(json.dumps({"lin": self._command.lin_m_s, "yaw": self._command.yaw_rad_s}))
        self._last_sent_s = run_time_s
        self.sent += 1

    def close(self) -> None:
        self._vel.undeclare()  # type: ignore[no-untyped-call]
        self._morph.undeclare()  # type: ignore[no-untyped-call]
