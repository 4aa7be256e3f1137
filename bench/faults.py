"""The fault matrix (``make faults``): every fault the robot may meet, injected into the real ``goatd run`` driving
the real ``goatd sim``, and what the daemon did about it.

Each fault gets a fresh simulator and daemon (bench/sim/rig.py, the shipped config's control section), an
operator driving straight at ``DRIVE_M_S``, and ``goatd record`` recording everything alongside in its own process.
After ``SETTLE_S`` of driving the fault is injected: a link fault on ``sim/fault`` (bench/sim/link_faults.py), a
signal to the daemon, or something the operator does. It is cleared after its ``hold_s`` where it can be. Measured:

* **survived**: the daemon still running at the end, or (for a device gone for good) exited with status 1 and
  the reason on stderr, which is what makes systemd restart it;
* **stop**: the time from the injection until every wheel's goal *at the emulated motors* is zero (polled on
  ``sim/motors``, the motors' own registers, every ``POLL_S``, and timed to the arrival of the packet that zeroed
  the last of them, or to the Bus Watchdog's trip, which the emulator stamps). For a fault that must stop the
  wheels the budget is ``STOP_TARGET_S`` (100 ms), plus the command or IMU timeout and the ramp where the stop is
  by design a ramp after a timeout; for the others the goals must not drop at all;
* **resume**: the time from clearing the fault until the wheels' goals are back at 80 % of their speed before it
  (target ``RESUME_TARGET_S``, 1 s, the ramp included), timed to the packet as the stop is;
* **reported**: the fault names ``state`` carried meanwhile, and the diag counters that moved;
* **recording**: the ``goatd record`` log read back: nothing dropped, and ``state``'s ``seq`` without a gap.

Writes ``reports/faults/faults.md`` and ``faults.json``; ``--strict`` exits 1 when a row misses its target.
A benchmark-style run, outside ``make test`` (the test suite runs one row of it as a smoke test).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import zenoh

# The live evaluation's wider reply margins: here the simulator, both emulators, the daemon, the recorder and this
# process share 2 cores, and the default 4 ms margin is for a robot whose only load is goatd.
from bench.live_eval import LINK_YAML
from bench.report_files import write_report
from bench.sim.rig import (
    COMMAND_PERIOD_S,
    Daemon,
    Operator,
    RigError,
    daemon,
    loopback_keys,
    operator_session,
    simulator,
    write_config,
)
from drivers.dynamixel.control_table import VELOCITY_UNIT_RAD_S
from drivers.fake.process import terminate
from goatd.base.formats.robot_log import read_robot_log
from goatd.base.layout import WHEELS
from goatd.daemon import config
from goatd.zenoh_session import TlsSettings, key

ROBOT = "faults"
DRIVE_M_S = 0.3
SETTLE_S = 2.0
"""Driving before the fault: the wheels at speed and the estimator settled."""
POLL_S = 0.02
"""The goal watch's period: each query takes the emulator's lock and brings its physics up to now, so polling much
faster perturbs the very replies being measured."""
STOP_TARGET_S = 0.1
RESUME_TARGET_S = 1.0
MOVING_FRACTION = 0.8
"""Back to this fraction of the speed before the fault counts as resumed; below it during a fault that must not
stop the wheels counts as an interruption."""
AFTER_CLEAR_S = 3.0
"""How long after clearing a fault the run waits for the wheels to resume."""
REPORT_DIR = Path("reports/faults")
FUZZ_PER_KEY = 1000
FLOOD_MESSAGES = 20000
CONTROL = config.loads("robot: {id: x}\n").control
MOTORS = config.loads("robot: {id: x}\n").motors
M_S_PER_UNIT = VELOCITY_UNIT_RAD_S * MOTORS.wheels.radius_m
"""A goal velocity unit (0.229 rpm) as rim speed."""


@dataclass
class GoalWatch:
    """The wheels' goal velocities at the emulated motors (motor units), polled on ``sim/motors``."""

    session: zenoh.Session
    robot: str
    wheel_ids: tuple[int, ...]
    samples: list[tuple[float, tuple[int, ...]]] = field(default_factory=list)
    changed_s: dict[float, float] = field(default_factory=dict)
    """Per sample (by its time), when the last of its wheel goals changed at the emulated motors (monotonic s)."""
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="goal-watch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                replies = list(self.session.get(key(self.robot, "sim/motors"), timeout=0.5))
            except zenoh.ZError:
                replies = []
            for reply in replies:
                if reply.ok is None:
                    continue
                motors = json.loads(reply.ok.payload.to_string())
                goals = tuple(int(motors[str(i)]["goal_velocity"]) for i in self.wheel_ids)
                changed = max(float(motors[str(i)]["goal_velocity_since_s"]) for i in self.wheel_ids)
                with self._lock:
                    now = time.monotonic()
                    self.samples.append((now, goals))
                    self.changed_s[now] = changed
            self._stop.wait(max(0.0, POLL_S - (time.monotonic() - started)))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def between(self, t0: float, t1: float) -> list[tuple[float, tuple[int, ...]]]:
        with self._lock:
            return [(t, g) for t, g in self.samples if t0 <= t <= t1]

    def speed_before(self, t: float) -> float:
        """The mean |goal| over the second before ``t`` (motor units)."""
        window = self.between(t - 1.0, t)
        if not window:
            raise RigError("no goal samples before the fault: is the simulator answering sim/motors?")
        return sum(sum(abs(v) for v in g) / len(g) for _, g in window) / len(window)

    def stopped_until(self, t0: float, t1: float) -> float | None:
        """Seconds from ``t0`` to the start of the stretch of all-zero goals that lasts until ``t1`` (when the last
        wheel's goal went to zero at the motors, not when a poll saw it); None when the last sample before ``t1`` is
        not all zero (a zero goal that came back earlier is no stop)."""
        return self.final_stretch(t0, t1, lambda goals: not any(goals))

    def final_stretch(self, t0: float, t1: float, predicate: Callable[[tuple[int, ...]], bool]) -> float | None:
        """Seconds from ``t0`` to the start of the last stretch of goals satisfying ``predicate`` that lasts until
        ``t1``, timed to when its first goals took effect; None when the last sample before ``t1`` fails it."""
        window = self.between(t0, t1)
        if not window or not predicate(window[-1][1]):
            return None
        start, before = window[-1][0], t0
        for t, goals in reversed(window):
            if not predicate(goals):
                before = t
                break
            start = t
        return self._took_effect(start, before) - t0

    def interruptions(self, t0: float, t1: float, predicate: Callable[[tuple[int, ...]], bool]) -> list[list[float]]:
        """The stretches between ``t0`` and ``t1`` whose goals fail ``predicate``, as [start, end] seconds from
        ``t0`` at the polls that saw them begin and end (an end of ``t1 - t0``: still failing at ``t1``)."""
        out: list[list[float]] = []
        began: float | None = None
        for t, goals in self.between(t0, t1):
            if not predicate(goals) and began is None:
                began = t
            elif predicate(goals) and began is not None:
                out.append([began - t0, t - t0])
                began = None
        if began is not None:
            out.append([began - t0, t1 - t0])
        return out

    def _took_effect(self, t: float, before: float) -> float:
        """When the goals the sample at ``t`` read took effect: the emulator's stamp of the last change, within the
        poll interval that saw it (``before``, ``t``]."""
        with self._lock:
            changed = self.changed_s.get(t, t)
        return min(t, max(before, changed))


@dataclass
class Run:
    """One fault's rig: the simulator, the daemon, the operator, the goal watch and the recorder."""

    tmp: Path
    daemon: Daemon
    operator: Operator
    watch: GoalWatch
    recorder: subprocess.Popen[bytes]
    recording: Path
    operator_ports: tuple[int, ...]
    op_session: zenoh.Session
    """The operator's own session (the rig's observes): the one a lost peer loses."""
    keys: dict[str, TlsSettings]
    """The run's mutual-TLS credentials (goatd.keys): robot, operator, reader, and a stranger from another CA."""
    notes: list[str] = field(default_factory=list)

    @property
    def robot(self) -> str:
        return self.daemon.robot

    def link_fault(self, fault: dict[str, Any]) -> None:
        self.daemon.session.put(key(self.robot, "sim/fault"), json.dumps(fault))

    def put(self, suffix: str, payload: bytes | str) -> None:
        """A command, from the operator's session."""
        self.op_session.put(key(self.robot, suffix), payload)

    def diag(self) -> dict[str, Any]:
        return self.daemon.messages.latest("diag") or {}


@dataclass(frozen=True)
class Fault:
    name: str
    inject: Callable[[Run], None]
    clear: Callable[[Run], None] | None = None
    hold_s: float = 2.0
    must_stop: bool = True
    by_motor_watchdog: bool = False
    """The daemon cannot reach the motors (its bus is gone, or it is stopped): their own Bus Watchdog stops the
    wheels, so the floor and the budget are motors.bus_watchdog_s (the stop is timed to the trip itself)."""
    stop_after_s: float = 0.0
    """A stop by design after a timeout (command_timeout_s, imu_stop_s): its budget is this, plus the ramp from the
    speed before the fault at the acceleration limit, plus STOP_TARGET_S; 0: an immediate stop, STOP_TARGET_S."""
    may_hold: bool = False
    """A fault that need not stop the wheels but makes motor reads fail, which hold them by design: met when they are
    back within RESUME_TARGET_S of the injection."""
    exits: bool = False
    """A device gone for good: the daemon must exit 1 with the reason after daemon.device_lost_exit_s."""
    config_yaml: str = ""
    note: str = ""


@dataclass
class Row:
    fault: str
    survived: bool
    outcome: str
    stop_s: float | None
    stop_budget_s: float | None
    interrupted: bool | None
    resume_s: float | None
    interruptions_s: list[list[float]]
    """Each stretch with the wheels' goals below MOVING_FRACTION of their speed before the fault, as [start, end] s
    after the injection (at the polls that saw it)."""
    reported: list[str]
    counters: dict[str, Any]
    recording: str
    recording_ok: bool
    met: bool
    note: str


# --- the faults ---------------------------------------------------------------------------------------------


def _link(fault: dict[str, Any]) -> Callable[[Run], None]:
    return lambda run: run.link_fault(fault)


def _stall(run: Run) -> None:
    run.daemon.process.send_signal(signal.SIGSTOP)


def _resume(run: Run) -> None:
    run.daemon.process.send_signal(signal.SIGCONT)


def _mute_operator(run: Run) -> None:
    run.operator.close()


def _unmute_operator(run: Run) -> None:
    run.operator = Operator(run.op_session, run.robot, (DRIVE_M_S, 0.0))


def _reboot(run: Run) -> None:
    run.put("cmd/reboot", json.dumps({"motor": "wheel.front_left"}))


def _hostile_payloads(rng: random.Random) -> Iterator[bytes]:
    fixed = [
        b'{"lin": ' + b"9" * 400 + b', "yaw": 0}',
        b"[" * 2000 + b"]" * 2000,
        b'{"lin": 1e999, "yaw": 0}',
        b"\xff\xfe",
        b"",
        b"null",
        b'{"shape": {"a": 1}}',
        b'{"tendon": [' + b"9" * 400 + b", 1]}",
        b"{" * 5000,
    ]
    for i in range(FUZZ_PER_KEY):
        if i < len(fixed):
            yield fixed[i]
        else:
            yield bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))


def _fuzz(run: Run) -> None:
    rng = random.Random(12)
    session = run.op_session
    for suffix in ("cmd/vel", "cmd/morph", "cmd/reboot"):
        publisher = session.declare_publisher(key(run.robot, suffix))
        for payload in _hostile_payloads(rng):
            publisher.put(payload)
            time.sleep(0.0005)  # not a flood (that is its own row): every one must reach the daemon
        publisher.undeclare()  # type: ignore[no-untyped-call]


def _flood(run: Run) -> None:
    publisher = run.op_session.declare_publisher(key(run.robot, "cmd/vel"))
    payload = json.dumps({"lin": DRIVE_M_S, "yaw": 0.0})
    for _ in range(FLOOD_MESSAGES):
        publisher.put(payload)
    publisher.undeclare()  # type: ignore[no-untyped-call]


def _peer_lost(run: Run) -> None:
    run.operator.close()
    run.op_session.close()  # type: ignore[no-untyped-call]


def _peer_back(run: Run) -> None:
    daemon_port, sim_port = run.operator_ports
    run.op_session = operator_session(sim_port, tls=run.keys["operator"], tls_ports=(daemon_port,))
    run.operator = Operator(run.op_session, run.robot, (DRIVE_M_S, 0.0))


def _intruder(credentials: str | None) -> Callable[[Run], None]:
    """A peer that is no operator, sending stop commands at 50 Hz for a second: obeyed, they would stop the
    wheels within a tick. ``credentials``: none (plain TCP), or a certificate from another CA."""

    def inject(run: Run) -> None:
        tls = None if credentials is None else run.keys[credentials]
        port = run.daemon.port
        session = operator_session(tls=tls, tls_ports=(port,)) if tls is not None else operator_session(port)
        try:
            publisher = session.declare_publisher(key(run.robot, "cmd/vel"))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                publisher.put(json.dumps({"lin": 0.0, "yaw": 0.0}))
                time.sleep(0.02)
            publisher.undeclare()  # type: ignore[no-untyped-call]
        finally:
            session.close()  # type: ignore[no-untyped-call]

    return inject


FAULTS: tuple[Fault, ...] = (
    Fault("one motor silent", _link({"motor_silent": "wheel.front_left"}), _link({"motors_silent": False})),
    Fault("all motors silent", _link({"motors_silent": True}), _link({"motors_silent": False})),
    Fault("CRC errors on the bus", _link({"crc_errors_s": 30.0}), _link({"crc_errors_s": 0.0}), hold_s=1.0,
          note="a noise burst: every reply of every motor corrupt for 1 s; the reads fail, which holds the wheels "
               "by design"),
    Fault("late replies", _link({"late_replies_s": 0.03}), _link({"late_replies_s": 0.0}),
          note="every reply 30 ms late, past every deadline: the reads fail while it lasts"),
    Fault("stray replies", _link({"stray_replies": 5}), hold_s=1.0, must_stop=False, may_hold=True,
          note="5 well-formed replies nobody asked for, as a babbling device's"),
    Fault("hardware error", _link({"hardware_error": {"motor": "wheel.front_left", "error": "overload"}}), _reboot,
          note="cleared by cmd/reboot of the motor"),
    Fault("bus device gone", _link({"motors_disconnect": True}), exits=True, hold_s=12.0, by_motor_watchdog=True,
          note="the bus's pty closed (the adapter pulled); the motors' Bus Watchdog stops the wheels"),
    Fault("IMU garbage", _link({"imu_garbage": 2000}), hold_s=1.0, must_stop=False),
    Fault("IMU checksum errors", _link({"imu_bad_checksums": 20}), hold_s=1.0, must_stop=False),
    Fault("IMU muted", _link({"imu_mute_s": 2.0}), hold_s=2.0, stop_after_s=CONTROL.imu_stop_s,
          note="a stop by design: a ramp once the sample is imu_stop_s old"),
    Fault("IMU device gone", _link({"imu_disconnect": True}), exits=True, hold_s=12.0,
          stop_after_s=CONTROL.imu_stop_s),
    Fault("no commands", _mute_operator, _unmute_operator, stop_after_s=CONTROL.command_timeout_s,
          note="a stop by design: a ramp after command_timeout_s"),
    Fault("malformed and fuzzed commands", _fuzz, hold_s=0.5, must_stop=False,
          note=f"{FUZZ_PER_KEY} hostile payloads on each of cmd/vel, cmd/morph, cmd/reboot while driving"),
    Fault("command flood", _flood, hold_s=0.5, must_stop=False,
          note=f"{FLOOD_MESSAGES} cmd/vel as fast as one publisher sends"),
    Fault("daemon stalled 1.5 s", _stall, _resume, hold_s=1.5, by_motor_watchdog=True,
          note="SIGSTOP then SIGCONT; the motors' Bus Watchdog (100 ms) stops the wheels meanwhile"),
    Fault("Zenoh peer lost and back", _peer_lost, _peer_back, stop_after_s=CONTROL.command_timeout_s,
          note="the operator's session closed for 2 s, then a new one"),
    Fault("unauthenticated peer", _intruder(None), hold_s=0.5, must_stop=False,
          note="a plain TCP peer sending stop commands at 50 Hz for 1 s to the daemon's TLS port"),
    Fault("certificate from another CA", _intruder("stranger"), hold_s=0.5, must_stop=False,
          note="the operator's Common Name, signed by a CA the robot does not trust, sending stop commands"),
)  # fmt: skip


# --- running one ----------------------------------------------------------------------------------------------


@contextmanager
def _rig(tmp: Path, fault: Fault) -> Iterator[Run]:
    """The robot as shipped: the daemon behind mutual TLS, admitting its operator to command it; the recorder
    with a reader's certificate; this process's observing session with the operator's."""
    keys = loopback_keys(tmp)
    with ExitStack() as stack:
        sim = stack.enter_context(simulator(tmp, ROBOT))
        run_daemon = stack.enter_context(
            daemon(
                tmp,
                sim,
                LINK_YAML + fault.config_yaml,
                topics=("state", "diag"),
                tls=keys["robot"],
                operator_tls=keys["operator"],
                operators=["operator"],
            )
        )
        assert sim.port is not None
        ports = (run_daemon.port, sim.port)
        recording = tmp / "run.robot.jsonl.gz"
        record_config = write_config(
            tmp / "record.yaml", ROBOT, connect=(sim.port,), tls=keys["reader"], tls_connect=(run_daemon.port,)
        )
        with (tmp / "record.err").open("wb") as err:
            recorder = subprocess.Popen(
                [sys.executable, "-m", "goatd", "record", "--config", str(record_config), "--out", str(recording)],
                stdout=subprocess.DEVNULL,
                stderr=err,
            )
        stack.callback(terminate, recorder)
        wheel_ids = tuple(getattr(MOTORS.wheels, w).id for w in WHEELS)
        watch = GoalWatch(run_daemon.session, ROBOT, wheel_ids)
        watch.start()
        stack.callback(watch.close)
        op_session = operator_session(sim.port, tls=keys["operator"], tls_ports=(run_daemon.port,))
        operator = Operator(op_session, ROBOT, (DRIVE_M_S, 0.0))
        run = Run(tmp, run_daemon, operator, watch, recorder, recording, ports, op_session, keys)
        stack.callback(_close_operator, run)
        yield run


def _close_operator(run: Run) -> None:
    # The operator and its session as they are now (a fault may have replaced or already closed them).
    for close in (run.operator.close, run.op_session.close):
        try:
            close()
        except (zenoh.ZError, RuntimeError) as exc:
            print(f"(teardown: {exc})", file=sys.stderr)


def run_fault(fault: Fault, tmp: Path) -> Row:
    with _rig(tmp, fault) as run:
        messages = run.daemon.messages
        run.daemon.wait_for("state", lambda s: s["seq"] > 5, 30.0)
        time.sleep(SETTLE_S)
        diag_before = run.diag()
        state_index = messages.count("state")
        t_inject = time.monotonic()
        speed = run.watch.speed_before(t_inject)
        # A stop by design is a ramp after its timeout: from the speed before the fault, at the acceleration limit.
        ramp_s = speed * M_S_PER_UNIT / CONTROL.max_accel_m_s2 if fault.stop_after_s else 0.0
        budget_s = fault.stop_after_s + ramp_s + STOP_TARGET_S
        if fault.by_motor_watchdog:
            budget_s = MOTORS.bus_watchdog_s
        fault.inject(run)
        exit_code: int | None = None
        if fault.exits:
            try:
                exit_code = run.daemon.process.wait(timeout=fault.hold_s + 10.0)
            except subprocess.TimeoutExpired:
                exit_code = None
            t_clear = time.monotonic()
        else:
            time.sleep(fault.hold_s)
            t_clear = time.monotonic()
            if fault.clear is not None:
                fault.clear(run)
            time.sleep(AFTER_CLEAR_S)
        t_end = time.monotonic()
        states, _ = messages.since("state", state_index)
        reported = sorted({name.split(":")[0] for s in states for name in s["faults"]})
        diag_after = run.diag()
        alive = run.daemon.process.poll() is None
        stderr = run.daemon.stderr()
        stopped = run.watch.stopped_until(t_inject, t_clear)

        def moving(goals: tuple[int, ...]) -> bool:
            # The mean: a steering correction that slows one side is not an interruption.
            return sum(abs(v) for v in goals) / len(goals) >= MOVING_FRACTION * speed

        gaps = run.watch.interruptions(t_inject, t_end, moving)
        interrupted = bool(gaps)
        # Back at speed for good: a brief return between two holds is not the end of the fault.
        if fault.exits:
            resume = None
        elif fault.must_stop:
            resume = run.watch.final_stretch(t_clear, t_end, moving)
        elif interrupted:  # a fault that must not stop them: back how long after the injection
            resume = run.watch.final_stretch(t_inject, t_end, moving)
        else:
            resume = None
        if alive:
            run.daemon.stop()
        terminate(run.recorder)
        recording, recording_ok = _check_recording(run.recording)
    if fault.exits:
        survived = exit_code == 1 and "has been gone for" in stderr
        outcome = f"exit {exit_code}: " + (_reason(stderr) or "no reason on stderr")
    else:
        survived = alive
        outcome = "running" if alive else f"died: {_reason(stderr) or 'no reason on stderr'}"
    counters = _counter_deltas(diag_before, diag_after)
    if fault.must_stop:
        stop_ok = stopped is not None and stopped <= budget_s
        resume_ok = fault.exits or (resume is not None and resume <= RESUME_TARGET_S)
    else:
        # Not interrupted; or, where a failed read holds the wheels by design, back within the resume target.
        stop_ok = not interrupted or fault.may_hold
        resume_ok = not interrupted or (fault.may_hold and resume is not None and resume <= RESUME_TARGET_S)
    if fault.name in ("unauthenticated peer", "certificate from another CA"):
        # Refused, and never heard: not one of its commands reached the daemon's handlers.
        heard = counters.get("commands.received.cmd/vel", 0)
        stop_ok = stop_ok and heard <= (t_end - t_inject) / COMMAND_PERIOD_S + 5
    met = survived and stop_ok and resume_ok and recording_ok
    return Row(
        fault=fault.name,
        survived=survived,
        outcome=outcome,
        stop_s=stopped,
        stop_budget_s=budget_s if fault.must_stop else None,
        interrupted=None if fault.must_stop else interrupted,
        resume_s=resume,
        interruptions_s=[[round(a, 3), round(b, 3)] for a, b in gaps],
        reported=reported,
        counters=counters,
        recording=recording,
        recording_ok=recording_ok,
        met=met,
        note=fault.note + ("; " + "; ".join(run.notes) if run.notes else ""),
    )


def _reason(stderr: str) -> str | None:
    lines = [line for line in stderr.splitlines() if line.startswith("goatd: ")]
    return lines[-1].removeprefix("goatd: ")[:160] if lines else None


COUNTERS = (
    ("loop", "overruns"),
    ("bus", "read_timeouts"),
    ("bus", "write_errors"),
    ("bus", "write_gaps"),
    ("bus", "reboots"),
    ("imu", "bad_checksums"),
    ("imu", "resyncs"),
    ("imu", "counter_gaps"),
    ("estimator", "resets"),
    ("zenoh", "handler_errors"),
)


def _counter_deltas(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for section, name in COUNTERS:
        a, b = after.get(section, {}).get(name), before.get(section, {}).get(name, 0)
        if isinstance(a, int | float) and a != b:
            out[f"{section}.{name}"] = a - (b or 0)
    for what in ("received", "rejected"):
        a_map = after.get("commands", {}).get(what, {})
        b_map = before.get("commands", {}).get(what, {})
        for topic, n in a_map.items():
            if n != b_map.get(topic, 0):
                out[f"commands.{what}.{topic}"] = n - b_map.get(topic, 0)
    lost = after.get("bus", {}).get("lost", {})
    if lost.get("reopened"):
        out["bus.lost.reopened"] = lost["reopened"]
    return out


TELEMETRY = ("state", "sensors", "diag")
"""What the recording must hold completely; commands (a fuzzer's, a flood's) may be dropped, and are counted."""


def _check_recording(path: Path) -> tuple[str, bool]:
    if not path.exists():
        return "no recording", False
    log = read_robot_log(path)
    seqs = [r.data["seq"] for r in log.records("state")]
    gaps = sum(1 for a, b in itertools.pairwise(seqs) if b != a + 1)
    lost = sum(n for topic, n in log.dropped.items() if topic in TELEMETRY)
    commands = sum(n for topic, n in log.dropped.items() if topic not in TELEMETRY)
    text = f"{len(seqs)} states, {gaps} seq gaps, {lost} telemetry dropped" + (
        f", {commands} commands dropped" if commands else ""
    )
    if log.truncated:
        text += ", truncated"
    return text, bool(seqs) and lost == 0 and gaps == 0 and not log.truncated


# --- the report -------------------------------------------------------------------------------------------------


def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value * 1e3:.0f} ms"


def _spread_ms(values: Sequence[float | None]) -> str:
    """One run's figure, or the mean (min–max) of several; a run without the figure is counted apart."""
    got = [v for v in values if v is not None]
    if not got:
        return "–"
    if len(values) == 1:
        return _ms(got[0])
    text = f"{_ms(sum(got) / len(got))} ({min(got) * 1e3:.0f}–{max(got) * 1e3:.0f})"
    return text + (f", none in {len(values) - len(got)}" if len(got) < len(values) else "")


def _count(flags: Sequence[bool], label: str) -> str:
    return label if len(flags) == 1 else f"{label} {sum(flags)}/{len(flags)}"


def report_markdown(rows: Sequence[Row], *, when: str) -> str:
    """The table, a line per fault; where the matrix ran several times, each cell over its runs."""
    by_fault: dict[str, list[Row]] = {}
    for r in rows:
        by_fault.setdefault(r.fault, []).append(r)
    runs = max(len(v) for v in by_fault.values()) if by_fault else 0
    lines = [
        "# Fault matrix",
        "",
        f"`python -m bench.faults --runs {runs}` ({when}): a fresh `goatd sim` and `goatd run` per fault and run, the "
        f"shipped control settings ({1.0 / CONTROL.period_s:g} Hz), driving at {DRIVE_M_S} m/s, `goatd record` "
        "alongside. Stop: injection to every wheel goal at the emulated motors zero (target in brackets; – for a "
        "fault that must not stop them, whose column says whether the goals dipped below 80 %). The stop is the "
        "start of the zero goals that last until the fault is cleared. Resume: clearing to the goals back at 80 % "
        "of their speed for good (target 1 s; for a fault that must not stop them, the injection to back at speed). "
        + ("A cell over several runs is the mean (min–max); a count is of the runs." if runs > 1 else ""),
        "",
        "| fault | survived | stop | resume | reported | counters | recording | target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, group in by_fault.items():
        first = group[0]
        if first.stop_budget_s is not None:
            stop = f"{_spread_ms([r.stop_s for r in group])} (≤ {_ms(first.stop_budget_s)})"
        else:
            held = [bool(r.interrupted) for r in group]
            stop = _count(held, "held, then back") if any(held) else "not interrupted"
        # Every run survived: the first's words stand for all (an exit's reason differs only in its timings).
        outcomes = [first.outcome] if all(r.survived for r in group) else sorted({r.outcome for r in group})
        survived = "; ".join(outcomes) + (
            "" if len(group) == 1 else f" ({sum(r.survived for r in group)}/{len(group)})"
        )
        reported = sorted({fault for r in group for fault in r.reported})
        keys = list(dict.fromkeys(k for r in group for k in r.counters))
        counters = ", ".join(f"{k} {_range([r.counters.get(k, 0) for r in group])}" for k in keys) or "–"
        recording = first.recording if len(group) == 1 else _count([r.recording_ok for r in group], "complete")
        met = [r.met for r in group]
        verdict = ("met" if all(met) else "MISSED") if len(group) == 1 else f"met {sum(met)}/{len(met)}"
        lines.append(
            f"| {name} | {survived} | {stop} | {_spread_ms([r.resume_s for r in group])} | "
            f"{', '.join(reported) or '–'} | {counters} | {recording} | {verdict} |"
        )
    lines += ["", "Notes:"] + [f"- {name}: {g[0].note}" for name, g in by_fault.items() if g[0].note]
    return "\n".join(lines) + "\n"


def _range(values: Sequence[Any]) -> str:
    low, high = min(values), max(values)
    return f"{low}" if low == high else f"{low}–{high}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.faults", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="*", help="run only the faults whose names contain one of these")
    parser.add_argument("--runs", type=int, default=1, help="run the matrix this many times, a round at a time")
    parser.add_argument("--out", type=Path, default=REPORT_DIR, help=f"report folder (default {REPORT_DIR})")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a row misses its target")
    args = parser.parse_args(argv)
    chosen = [f for f in FAULTS if not args.only or any(o.lower() in f.name.lower() for o in args.only)]
    if not chosen:
        parser.error(f"no fault matches {args.only}; the faults: {[f.name for f in FAULTS]}")
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    rows: list[Row] = []
    started = time.monotonic()
    # Round after round rather than a fault's runs back to back: a slow spell of the host spreads over the faults.
    for run_index, fault in itertools.product(range(args.runs), chosen):
        with tempfile.TemporaryDirectory(prefix="goatd-fault-") as tmp:
            t0 = time.monotonic()
            try:
                row = run_fault(fault, Path(tmp))
            except RigError as exc:
                row = Row(fault.name, False, f"rig failed: {str(exc)[:200]}", None, None, None, None, [], [], {},
                          "–", False, False, fault.note)  # fmt: skip
            rows.append(row)
            print(f"[{run_index + 1}/{args.runs}] {fault.name}: {row.outcome}, stop {_ms(row.stop_s)}, "
                  f"resume {_ms(row.resume_s)}, {'met' if row.met else 'MISSED'} ({time.monotonic() - t0:.0f} s)",
                  flush=True)  # fmt: skip
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()) + f", {time.monotonic() - started:.0f} s"
    runs = [{"run": i // len(chosen) + 1, **asdict(r)} for i, r in enumerate(rows)]
    print(f"wrote {write_report(args.out, 'faults', runs, report_markdown(rows, when=when), indent=2)}")
    return 1 if args.strict and not all(r.met for r in rows) else 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
