"""A scripted drive on the rig (bench/sim/rig.py): one continuous run through named segments, each a held
``cmd/vel`` with faults (``sim/fault``) and morphs (``cmd/morph``) at set times into it, recording what the daemon
published, the motion capture with the time each frame arrived, and when each segment ran.

:func:`drive` starts a fresh ``goatd sim`` (holding the script's start shape, its noise seed the run's) and a
``goatd run``, lets the estimator warm up on the robot at rest for ``SETTLE_S``, plays the script as an operator
would, and fails at once with the child's stderr when the simulator or the daemon exits. A segment's settling
margin and whether it is scored travel with it for the caller's scoring: the drive only plays it.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from bench.sim.rig import Daemon, Operator, daemon, simulator
from bench.sim.truth import Estimates, Truth, estimates_from_states, truth_from_mocap
from goatd.base import jsonsafe
from goatd.zenoh_session import key

SETTLE_S = 1.5
"""Still, after the daemon is up and before the first segment: the estimator's hidden state warms up at rest."""
CHECK_S = 0.2
"""How often the drive checks that the simulator and the daemon are still running."""


@dataclass(frozen=True, slots=True)
class Event:
    """Something the operator does ``at_s`` into a segment: a fault on ``sim/fault``, or a morph."""

    at_s: float
    fault: dict[str, Any] | None = None
    morph: str | None = None


@dataclass(frozen=True, slots=True)
class Segment:
    """``cmd/vel`` (forward m/s, yaw rad/s) held for ``duration_s``, with its events."""

    name: str
    what: str
    duration_s: float
    lin_m_s: float = 0.0
    yaw_rad_s: float = 0.0
    settle_s: float = 2.0
    """Not scored at the segment's start: the command's ramp, the robot's and the estimator's transients."""
    events: tuple[Event, ...] = ()
    scored: bool = True
    """False for a transition between segments."""


@dataclass(frozen=True, slots=True)
class Script:
    """Segments played one after the other, from a robot settled in ``start_shape`` (a named shape)."""

    name: str
    start_shape: str
    segments: tuple[Segment, ...]

    @property
    def scored(self) -> tuple[Segment, ...]:
        return tuple(s for s in self.segments if s.scored)


@dataclass
class Recording:
    """One seed's run: what the daemon published, the motion capture, and when each segment ran (Unix s)."""

    seed: int
    spans: list[tuple[float, float]] = field(default_factory=list)
    states: list[dict[str, Any]] = field(default_factory=list)
    mocap: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    """(when it arrived here, Unix s; the frame): the simulator's lag behind real time is measured from them."""
    wall_s: float = 0.0

    def on_mocap(self, sample: zenoh.Sample) -> None:
        """A Zenoh callback: keep the frame and its arrival time (a payload that is not JSON is dropped)."""
        arrived = time.time()
        try:
            self.mocap.append((arrived, jsonsafe.loads(sample.payload.to_bytes())))
        except ValueError:
            return

    def observed(self, muted: Sequence[tuple[float, float]] = ()) -> tuple[Truth, Estimates]:
        """The truth (on the host's clock) and the daemon's estimates (bench/sim/truth.py); the motion capture that
        arrived within the ``muted`` spans (Unix s) is dropped first."""
        kept = [(at, f) for at, f in self.mocap if not any(a <= at <= b for a, b in muted)]
        return truth_from_mocap([f for _, f in kept], [at for at, _ in kept]), estimates_from_states(self.states)

    def faults(self, start_s: float, end_s: float) -> dict[str, int]:
        """How many of the ticks within [start_s, end_s] carried each fault the daemon flagged, most first."""
        ticks = [s for s in self.states if start_s <= s["t"] <= end_s]
        return dict(Counter(f for s in ticks for f in s.get("faults") or ()).most_common())


def _wait_until(deadline: float, run: Daemon) -> None:
    """Sleep until ``deadline`` (Unix s); RigError as soon as the simulator or the daemon has exited."""
    while (left := deadline - time.time()) > 0:
        run.check_running()
        time.sleep(min(CHECK_S, left))
    run.check_running()


def _act(event: Event, run: Daemon, operator: Operator) -> None:
    if event.fault is not None:
        run.session.put(key(run.robot, "sim/fault"), jsonsafe.dumps(event.fault))
    if event.morph is not None:
        operator.morph(event.morph)


def drive(tmp: Path, script: Script, seed: int, robot: str, config_yaml: str = "", *, sim_yaml: str = "") -> Recording:
    """One continuous run of ``script`` on a fresh ``goatd sim`` (noise seed ``seed``; its config the rig's plus
    ``sim_yaml``) and ``goatd run`` (its config the rig's plus ``config_yaml``) for robot id ``robot``; their
    configs and logs go to ``tmp``. RigError, with the child's stderr, when one does not come up or exits during
    the run."""
    started = time.monotonic()
    scenario = tmp / f"hold_{script.start_shape}.yaml"
    scenario.write_text(
        f"name: hold_{script.start_shape}\nkind: static\nduration_s: 3600\nstart_shape: {script.start_shape}\n"
    )
    recording = Recording(seed)
    with (
        simulator(
            tmp, robot, "--scenario", str(scenario), "--seed", str(seed), name=f"sim_seed{seed}", config_yaml=sim_yaml
        ) as sim,
        daemon(tmp, sim, config_yaml, topics=("state",), name=f"daemon_seed{seed}") as run,
        Operator(run.session, robot) as operator,
    ):
        mocap = run.session.declare_subscriber(key(robot, "mocap"), recording.on_mocap)
        _wait_until(time.time() + SETTLE_S, run)
        for segment in script.segments:
            start = time.time()
            operator.command = (segment.lin_m_s, segment.yaw_rad_s)
            for event in segment.events:
                _wait_until(start + event.at_s, run)
                _act(event, run, operator)
            _wait_until(start + segment.duration_s, run)
            recording.spans.append((start, time.time()))
        operator.command = (0.0, 0.0)
        mocap.undeclare()  # type: ignore[no-untyped-call]
        recording.states = run.messages.all("state")
    recording.wall_s = time.monotonic() - started
    return recording
