"""``goatd run``: the controller's safety rules on made-up ticks, then end to end: ``goatd sim`` and ``goatd run``
in their own processes on the simulator's ptys, a loopback Zenoh session commanding and watching, and sd_notify
on a test socket."""

from __future__ import annotations

import json
import signal
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.sim.rig import Daemon, Operator, daemon, simulator
from drivers.dynamixel.control_table import REGISTERS, VELOCITY_UNIT_RAD_S
from drivers.dynamixel.link import MotorLink
from drivers.interfaces import ImuSample, MotorSample, WheelState, WinchState
from goatd.base.layout import WHEELS
from goatd.daemon import config
from goatd.daemon.controller import Controller

# --- the controller, tick by tick ---------------------------------------------------------------------------


class FakeEstimator:
    """Frame points 0.5 m apart (left/right), forward speed ``lin``; NaN outputs on demand."""

    def __init__(self) -> None:
        self.metadata: dict[str, object] = {}
        self.lin_m_s = 0.0
        self.nan = False
        self.resets = 0
        self.steps = 0

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        self.steps += 1
        y = np.zeros(45, dtype=np.float32)
        points = y[:36].reshape(12, 3)
        points[[0, 2], 1] = 0.25
        points[[3, 5], 1] = -0.25
        y[36] = self.lin_m_s
        y[44] = -1.0
        if self.nan:
            y[:] = np.nan
        return y

    def reset(self) -> None:
        self.resets += 1


def _imu(t_s: float) -> ImuSample:
    return ImuSample(t_s, 0, 0.0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)


def _motors(hardware: tuple[tuple[int, tuple[str, ...]], ...] = ()) -> MotorSample:
    return MotorSample(0.0, tuple(WheelState(0.0, 0.0) for _ in range(4)), (WinchState(1.0, 0.0, 0.0),) * 2, hardware)


@dataclass
class Ticker:
    controller: Controller
    estimator: FakeEstimator
    now_s: float = 100.0
    outputs: list[Any] = field(default_factory=list)

    def tick(self, *, motors: MotorSample | None = None, read_ok: bool = True, imu_age_s: float = 0.005) -> Any:
        self.now_s += 0.05
        out = self.controller.step(
            now_s=self.now_s,
            dt_s=0.05,
            t_unix_s=1e9 + self.now_s,
            motors=(motors or _motors()) if read_ok else None,
            motor_fault=None if read_ok else "motors.read",
            imu=_imu(self.now_s - imu_age_s),
            imu_age_s=imu_age_s,
        )
        self.outputs.append(out)
        return out

    def command(self, lin: float, yaw: float = 0.0) -> None:
        self.controller.on_velocity(json.dumps({"lin": lin, "yaw": yaw}).encode(), self.now_s)


def _ticker(text: str = "") -> Ticker:
    cfg = config.loads("robot: {id: t}\n" + text)
    estimator = FakeEstimator()
    return Ticker(Controller(cfg, estimator, initial_tendon_m=(1.0, 1.0)), estimator)


def test_a_command_drives_the_wheels_through_pid_and_mixing_and_times_out_to_zero() -> None:
    t = _ticker()
    for _ in range(10):
        t.command(0.2)
        out = t.tick()
    assert out.state["faults"] == []
    left, right = out.state["wheels"]["left"], out.state["wheels"]["right"]
    # Estimated speed 0 against 0.2 m/s: feed-forward + K_p·e = 0.4, within the 0.4 m/s... rim speed limit.
    assert left == pytest.approx(right) and left > 0.2
    assert out.state["width"] == pytest.approx(0.5)
    for _ in range(int(0.5 / 0.05) + 1):
        out = t.tick()
    assert "cmd.timeout" in out.state["faults"]
    for _ in range(20):  # ramp at 1 m/s² from <= 0.72 m/s
        out = t.tick()
    assert out.wheels_m_s == (0.0, 0.0, 0.0, 0.0)


def test_a_failed_read_holds_the_wheels_at_zero_and_resumes_by_itself() -> None:
    t = _ticker()
    for _ in range(5):
        t.command(0.2)
        t.tick()
    t.command(0.2)
    out = t.tick(read_ok=False)
    assert out.wheels_m_s == (0.0,) * 4 and "motors.read" in out.state["faults"]
    t.command(0.2)
    out = t.tick()
    assert out.state["faults"] == [] and out.wheels_m_s[0] > 0.0


def test_a_hardware_error_stops_the_wheels_and_is_named() -> None:
    t = _ticker()
    t.controller.motor_names = {14: "wheel.front_right"}
    t.command(0.2)
    t.tick()
    t.command(0.2)
    out = t.tick(motors=_motors(((14, ("overload",)),)))
    assert out.wheels_m_s == (0.0,) * 4
    assert "motors.hardware.wheel.front_right:overload" in out.state["faults"]


def test_a_stale_imu_is_flagged_then_stops_the_wheels() -> None:
    t = _ticker()
    t.command(0.2)
    out = t.tick(imu_age_s=0.1)
    assert "imu.stale" in out.state["faults"] and "imu.stop" not in out.state["faults"]
    t.command(0.2)
    out = t.tick(imu_age_s=0.3)
    assert "imu.stop" in out.state["faults"]


def test_non_finite_estimates_keep_the_last_width_and_reset_the_hidden_state() -> None:
    t = _ticker()
    t.command(0.1)
    t.tick()
    t.estimator.nan = True
    out = t.tick()
    assert "estimator.nonfinite" in out.state["faults"]
    assert out.state["width"] == pytest.approx(0.5) and out.state["width_origin"] == "last_good"
    assert t.estimator.resets == 1
    assert out.state["frame_points"] is None


def test_malformed_and_out_of_range_commands_are_rejected_and_counted() -> None:
    t = _ticker()
    for payload in (b"\xff", b"[1]", b'{"lin": "fast", "yaw": 0}', b'{"lin": NaN, "yaw": 0}', b'{"lin": 0.1}'):
        t.controller.on_velocity(payload, t.now_s)
    t.controller.on_morph(b'{"shape": "banana"}')
    t.controller.on_morph(b'{"tendon": [0.1, 1.0]}')
    t.controller.on_morph(b'{"shape": "rover", "tendon": [1, 1]}')
    assert t.controller.commands.rejected == {"cmd/vel": 5, "cmd/morph": 3}
    assert t.controller.last_cmd_s is None  # a rejected command does not feed the timeout
    t.controller.on_velocity(b'{"lin": 9, "yaw": -9}', t.now_s)
    assert (t.controller.cmd_lin_m_s, t.controller.cmd_yaw_rad_s) == (0.4, -1.0)
    assert t.controller.commands.clamped == 1


HOSTILE_PAYLOADS = (
    b'{"lin": ' + b"9" * 400 + b', "yaw": 0}',  # past a float: OverflowError
    b'{"lin": ' + b"9" * 5000 + b', "yaw": 0}',  # past sys.get_int_max_str_digits: ValueError
    b'{"lin": -' + b"9" * 400 + b', "yaw": 0}',
    b"[" * 1000 + b"]" * 1000,  # RecursionError inside json
    b'{"lin": ' + b"[" * 3000 + b"]" * 3000 + b', "yaw": 0}',
    b'{"lin": 1e999, "yaw": 0}',
    b'{"lin": 0, "yaw": 0, "lin": 0.3}',  # a duplicate key is not refused by JSON; the last one wins
    b"",
)


def test_payloads_that_raise_inside_json_or_float_are_rejected_and_counted_like_any_other() -> None:
    t = _ticker()
    for payload in HOSTILE_PAYLOADS[:-2]:
        t.controller.on_velocity(payload, t.now_s)
    assert t.controller.commands.received["cmd/vel"] == len(HOSTILE_PAYLOADS) - 2
    assert t.controller.commands.rejected["cmd/vel"] == len(HOSTILE_PAYLOADS) - 2
    assert t.controller.last_cmd_s is None
    t.controller.on_morph(b'{"tendon": [' + b"9" * 400 + b", 1]}")
    t.controller.on_morph(b'{"shape": ' + b"[" * 2000 + b"]" * 2000 + b"}")
    t.controller.on_reboot(b'{"motor": ' + b"9" * 400 + b"}")
    assert t.controller.commands.rejected == {"cmd/vel": 6, "cmd/morph": 2, "cmd/reboot": 1}
    last = t.controller.commands.last_rejection
    assert last is not None and len(last) < 300  # the log line and diag stay short
    assert t.tick().state["faults"] == []


@settings(max_examples=300, deadline=None)
@given(payload=st.one_of(st.binary(max_size=64), st.sampled_from(HOSTILE_PAYLOADS)))
def test_no_payload_on_any_key_escapes_as_an_exception_and_each_is_either_acted_on_or_rejected(
    payload: bytes,
) -> None:
    c = Controller(config.loads("robot: {id: t}\n"), FakeEstimator(), initial_tendon_m=(1.0, 1.0))
    c.on_velocity(payload, 0.0)
    c.on_morph(payload)
    c.on_reboot(payload)
    assert c.commands.received == {"cmd/vel": 1, "cmd/morph": 1, "cmd/reboot": 1}
    assert c.commands.rejected["cmd/vel"] + int(c.last_cmd_s is not None) == 1
    assert c.commands.rejected["cmd/reboot"] + len(c.reboot_requests) == 1
    assert c.commands.rejected["cmd/morph"] <= 1


def test_a_morph_moves_the_winch_goals_at_the_rate_limit() -> None:
    t = _ticker()
    t.controller.on_morph(b'{"shape": "rover"}')
    out = t.tick()
    assert out.winches_m == pytest.approx((1.0 + 0.05 * 0.05,) * 2)
    for _ in range(200):
        t.tick()
    assert t.controller.winch.values == pytest.approx((1.12, 1.12))
    assert t.tick().winches_m is None  # reached: not rewritten every tick


def test_a_reset_request_resets_the_hidden_state_before_the_next_step() -> None:
    t = _ticker()
    t.tick()
    t.controller.on_reset(b"")
    t.tick()
    assert t.estimator.resets == 1 and t.controller.estimator_resets == 1


def test_a_reboot_command_names_a_motor_on_the_bus_by_role_or_id() -> None:
    cfg = config.loads("robot: {id: t}\n")
    names = {11: "wheel.front_left", 12: "wheel.front_right", 21: "winch.left"}
    c = Controller(cfg, FakeEstimator(), initial_tendon_m=(1.0, 1.0), wheel_names=names)
    for payload in (b'{"motor": "wheel.front_right"}', b'{"motor": 21}', b'{"motor": 21}'):
        c.on_reboot(payload)
    assert c.reboot_requests == [12, 21]  # asked twice, rebooted once
    for payload in (b'{"motor": true}', b"{}", b'{"id": 11}', b'{"motor": 99}', b'{"motor": "wheel.middle"}'):
        c.on_reboot(payload)
    assert c.commands.rejected == {"cmd/reboot": 5}
    assert c.commands.last_rejection is not None and "wheel.front_left (11)" in c.commands.last_rejection


# --- end to end ---------------------------------------------------------------------------------------------

ROBOT = "e2e"
STATE_TIMEOUT_S = 40.0
REACT_TIMEOUT_S = 10.0
"""For the daemon to act on a command or a fault: a few ticks, however slowly a loaded machine runs it."""
e2e = pytest.mark.timeout(120)  # the first test also pays for the rig's bring-up (the simulator, then the daemon)


class Notify:
    """A datagram socket standing in for systemd's NOTIFY_SOCKET, read on its own thread as systemd reads it (the
    socket queues only ~10 messages, net.unix.max_dgram_qlen)."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._socket.bind(self.path)
        self._socket.settimeout(0.1)
        self._lock = threading.Lock()
        self._received: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                message = self._socket.recv(4096).decode()
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                self._received.append(message)

    def messages(self) -> list[str]:
        with self._lock:
            return list(self._received)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._socket.close()


@pytest.fixture(scope="module")
def notify(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Notify]:
    listener = Notify(tmp_path_factory.mktemp("notify") / "notify.sock")
    try:
        yield listener
    finally:
        listener.close()


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory, notify: Notify) -> Iterator[Daemon]:
    """``goatd sim`` and ``goatd run`` for the module, with sd_notify on the test's socket."""
    tmp = tmp_path_factory.mktemp("daemon")
    env = {"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": "400000"}
    with simulator(tmp, ROBOT) as sim, daemon(tmp, sim, env=env) as run:
        yield run


def _stopped(state: dict[str, Any]) -> bool:
    return state["wheels"]["left"] == state["wheels"]["right"] == 0.0


@e2e
def test_state_at_the_control_rate_with_estimates(rig: Daemon) -> None:
    rig.wait_for("state", lambda s: s["seq"] >= 5, STATE_TIMEOUT_S)
    first = rig.messages.count("state")
    time.sleep(2.0)
    got, _ = rig.messages.since("state", first)
    # 20 Hz nominal; a loaded 2-core machine may drop some (DROP congestion control, overruns).
    assert 25 <= len(got) <= 45, len(got)
    seqs = [s["seq"] for s in got]
    assert seqs == sorted(seqs)
    last = got[-1]
    assert last["schema"] == "goatd.state/1"
    assert len(last["frame_points"]) == 12 and all(len(p) == 3 for p in last["frame_points"])
    assert 0.3 < last["width"] < 1.0  # the circle (0.70 m in the simulation)
    assert np.linalg.norm(last["gravity"]) == pytest.approx(1.0, abs=0.2)
    assert _stopped(last)


def _centre_xy(mocap: dict[str, Any]) -> npt.NDArray[np.float64]:
    return np.asarray(np.mean(mocap["positions_m"], axis=0)[:2], dtype=np.float64)


@e2e
def test_a_velocity_command_drives_the_robot_and_its_timeout_stops_it(rig: Daemon) -> None:
    start = _centre_xy(rig.wait_for("mocap", lambda m: True, STATE_TIMEOUT_S))
    with Operator(rig.session, rig.robot, (0.2, 0.0)):
        # The wheel goals and the estimate follow the command, and the robot moves (each wait fails the test).
        rig.wait_for(
            "state",
            lambda s: (
                s["cmd"] == {"lin": 0.2, "yaw": 0.0}
                and s["wheels"]["left"] > 0.1
                and s["wheels"]["right"] > 0.1
                and s["lin_vel"] is not None
                and s["lin_vel"][0] > 0.03
            ),
            REACT_TIMEOUT_S,
        )
        rig.wait_for("mocap", lambda m: np.linalg.norm(_centre_xy(m) - start) > 0.15, REACT_TIMEOUT_S)
    # No more commands: after 0.5 s the wheels ramp to zero, flagged.
    stopped = rig.wait_for("state", lambda s: "cmd.timeout" in s["faults"] and _stopped(s), REACT_TIMEOUT_S)
    assert stopped["cmd"] == {"lin": 0.0, "yaw": 0.0}


def _motor_registers(rig: Daemon) -> dict[int, dict[str, int]]:
    replies = list(rig.session.get(f"goat/{rig.robot}/sim/motors", timeout=5.0))
    assert replies and replies[0].ok is not None
    return {int(k): v for k, v in json.loads(replies[0].ok.payload.to_string()).items()}


@e2e
def test_a_velocity_command_becomes_the_wheel_goals_of_eqs_2_to_4_on_the_motors(rig: Daemon) -> None:
    lin, yaw = 0.15, 0.4
    motors = config.loads("robot: {id: x}\n").motors
    with Operator(rig.session, rig.robot, (lin, yaw)):
        rig.wait_for("state", lambda s: s["cmd"] == {"lin": lin, "yaw": yaw} and not s["faults"], REACT_TIMEOUT_S)
        time.sleep(1.5)  # past the acceleration ramp
        first = rig.messages.count("state")
        time.sleep(1.0)
        asked_unix_s = time.time()
        registers = _motor_registers(rig)
        time.sleep(0.3)
        states, _ = rig.messages.since("state", first)
    # Eqs. 2-3 give the command plus the PID's correction; eq. 4 mixes them at this tick's width.
    healthy = [s for s in states if not s["faults"]]  # a loaded VM loses the odd read: those ticks hold at zero
    assert len(healthy) >= 0.8 * len(states), [s["faults"] for s in states]
    unlimited = [s for s in healthy if s["wheels"]["limited"] is None]
    assert len(unlimited) >= 0.5 * len(healthy), [s["wheels"]["limited"] for s in healthy]
    for s in unlimited:
        u_lin, u_yaw = lin + s["pid"]["lin"], yaw + s["pid"]["yaw"]
        half = 0.5 * s["width"] * u_yaw
        assert s["wheels"]["left"] == pytest.approx(u_lin - half, abs=1e-12), s
        assert s["wheels"]["right"] == pytest.approx(u_lin + half, abs=1e-12), s
        assert s["width_origin"] == "estimated" and 0.3 < s["width"] < 1.0
    # On the motors: each side's goal register is that side's rim speed, per wheel sign and radius.
    # The PID moves the goals tick by tick: the register holds one of the goals sent around the query.
    near = [s["wheels"] for s in states if abs(s["t"] - asked_unix_s) < 0.2]
    assert near
    quantum_m_s = VELOCITY_UNIT_RAD_S * motors.wheels.radius_m
    for wheel in WHEELS:
        m = getattr(motors.wheels, wheel)
        goal_m_s = m.sign * registers[m.id]["goal_velocity"] * quantum_m_s
        side = "left" if wheel.endswith("left") else "right"
        sent = [w[side] for w in near]
        assert min(sent) - quantum_m_s <= goal_m_s <= max(sent) + quantum_m_s, (wheel, goal_m_s, sent)
        assert registers[m.id]["torque_enable"] == 1
    assert all(w["right"] > w["left"] for w in near)  # positive yaw: counter-clockwise, the right side faster


@e2e
def test_malformed_commands_are_counted_and_the_daemon_carries_on(rig: Daemon) -> None:
    vel = rig.session.declare_publisher(f"goat/{rig.robot}/cmd/vel")
    morph = rig.session.declare_publisher(f"goat/{rig.robot}/cmd/morph")
    try:
        for payload in (b"not json", b'{"lin": 1e999, "yaw": 0}', b'{"lin": 0.1}', b"[]"):
            vel.put(payload)
        morph.put(b'{"shape": "banana"}')
        diag = rig.wait_for(
            "diag",
            lambda d: d["commands"]["rejected"].get("cmd/vel", 0) >= 4 and d["commands"]["rejected"].get("cmd/morph"),
            REACT_TIMEOUT_S,
        )
        assert diag["schema"] == "goatd.diag/1"
        seq = rig.wait_for("state", lambda s: True, 1.0)["seq"]
        rig.wait_for("state", lambda s: s["seq"] > seq + 5, REACT_TIMEOUT_S)
        assert diag["loop"]["period_s"]["p50"] == pytest.approx(0.05, abs=0.01)
        assert diag["imu"]["rate_hz"] > 50.0
    finally:
        vel.undeclare()  # type: ignore[no-untyped-call]
        morph.undeclare()  # type: ignore[no-untyped-call]


DATA_KEYED = {"faults", "commands.received", "commands.rejected", "bus.counters.errors"}
"""Maps whose keys are data (fault names, command keys, error classes), not fields."""


def _field_paths(message: dict[str, Any], prefix: str = "") -> Iterator[str]:
    for name, value in message.items():
        path = f"{prefix}{name}"
        yield path
        if path in DATA_KEYED:
            continue
        item = value[0] if isinstance(value, list) and value and isinstance(value[0], dict) else value
        if isinstance(item, dict):
            yield from _field_paths(item, f"{path}.")


@e2e
def test_every_field_of_state_and_diag_is_documented_in_the_readme(rig: Daemon) -> None:
    import re

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    quoted = re.findall(r"`([^`\n]+)`", readme)
    state = rig.wait_for("state", lambda s: s["timing"] is not None, STATE_TIMEOUT_S)
    diag = rig.wait_for("diag", lambda d: d["bus"]["health"], REACT_TIMEOUT_S)
    assert diag["process"]["rss_kb"] > 50_000 and diag["process"]["threads"] >= 2
    missing = []
    for path in [*_field_paths(state), *_field_paths(diag)]:
        parent, _, leaf = path.rpartition(".")
        named = re.compile(rf"(^|[^\w.]){re.escape(leaf)}($|[^\w])")
        if path in quoted or (any(parent in q for q in quoted) and any(named.search(q) for q in quoted)):
            continue
        missing.append(path)
    assert not missing, f"README.md does not document {missing}"


@e2e
def test_config_queryable_and_liveliness(rig: Daemon) -> None:
    replies = list(rig.session.get(f"goat/{rig.robot}/config", timeout=5.0))
    assert replies and replies[0].ok is not None
    resolved = json.loads(replies[0].ok.payload.to_string())
    assert resolved["robot"]["id"] == rig.robot and resolved["control"]["rate_hz"] == 20.0
    alive = list(rig.session.liveliness().get(f"goat/{rig.robot}/alive", timeout=5.0))
    assert alive and alive[0].ok is not None


def _sim_fault(rig: Daemon, fault: dict[str, Any]) -> None:
    rig.session.put(f"goat/{rig.robot}/sim/fault", json.dumps(fault))


def _driving(state: dict[str, Any]) -> bool:
    return not state["faults"] and state["wheels"]["left"] > 0.05 and state["frame_points"] is not None


@e2e
def test_a_silent_bus_holds_the_wheels_at_zero_and_operation_resumes_when_it_answers(rig: Daemon) -> None:
    with Operator(rig.session, rig.robot, (0.2, 0.0)):
        rig.wait_for("state", _driving, REACT_TIMEOUT_S)
        resets = rig.wait_for("diag", lambda d: True, REACT_TIMEOUT_S)["estimator"]["resets"]
        _sim_fault(rig, {"motors_silent": True})
        held = rig.wait_for("state", lambda s: {"motors.read", "motors.timeout"} & set(s["faults"]), REACT_TIMEOUT_S)
        assert _stopped(held) and held["frame_points"] is None
        time.sleep(0.5)  # longer than daemon.estimator_gap_s
        rig.check_running()
        _sim_fault(rig, {"motors_silent": False})
        rig.wait_for("state", _driving, REACT_TIMEOUT_S)  # by itself: no command, no restart
        diag = rig.wait_for("diag", lambda d: d["estimator"]["resets"] > resets, REACT_TIMEOUT_S)
        assert diag["bus"]["read_timeouts"] + diag["faults"].get("motors.read", 0) > 0
        assert diag["bus"]["counters"]["errors"].get("MotorNoReply", 0) > 0, diag["bus"]["counters"]


@e2e
def test_a_hardware_error_stops_the_wheels_by_name_until_a_commanded_reboot(rig: Daemon) -> None:
    fault = "motors.hardware.wheel.front_left:overload error"
    with Operator(rig.session, rig.robot, (0.2, 0.0)):
        rig.wait_for("state", _driving, REACT_TIMEOUT_S)
        _sim_fault(rig, {"hardware_error": {"motor": "wheel.front_left", "error": "overload"}})
        stopped = rig.wait_for("state", lambda s: fault in s["faults"], REACT_TIMEOUT_S)
        assert _stopped(stopped)
        time.sleep(1.0)
        still = rig.latest()
        assert still is not None and fault in still["faults"]  # daemon.reboot_on_hardware_error is off
        assert rig.wait_for("diag", lambda d: True, REACT_TIMEOUT_S)["bus"]["reboots"] == 0
        rig.session.put(f"goat/{rig.robot}/cmd/reboot", json.dumps({"motor": "wheel.front_left"}))
        rig.wait_for("state", _driving, REACT_TIMEOUT_S)
        diag = rig.wait_for("diag", lambda d: d["bus"]["reboots"] == 1, REACT_TIMEOUT_S)
        assert diag["bus"]["reboot_failures"] == 0 and diag["commands"]["received"]["cmd/reboot"] == 1


@e2e
def test_a_silent_imu_is_flagged_stale_then_stops_the_wheels_until_it_streams_again(rig: Daemon) -> None:
    with Operator(rig.session, rig.robot, (0.2, 0.0)):
        rig.wait_for("state", _driving, REACT_TIMEOUT_S)
        since = rig.messages.count("state")
        _sim_fault(rig, {"imu_mute_s": 1.5})
        # Every state from the fault on is looked at: a stale IMU shows for only a few ticks before it stops.
        rig.wait_for("state", lambda s: "imu.stale" in s["faults"], REACT_TIMEOUT_S, since=since)
        stopped = rig.wait_for(
            "state", lambda s: "imu.stop" in s["faults"] and s["wheels"]["left"] == 0.0, REACT_TIMEOUT_S, since=since
        )
        assert stopped["cmd"]["lin"] == 0.2  # the command still stands: it is the IMU that stopped the wheels
        rig.wait_for("state", _driving, REACT_TIMEOUT_S)
        # The latest diag may predate the resume (it comes once a second, the rate is over the last second):
        # wait for the one that counts the stop and sees the stream back.
        rig.wait_for(
            "diag", lambda d: d["faults"].get("imu.stop", 0) > 0 and d["imu"]["rate_hz"] > 50.0, REACT_TIMEOUT_S
        )


@e2e
def test_sigterm_stops_within_a_second_and_systemd_heard_everything(rig: Daemon, notify: Notify) -> None:
    rig.wait_for("state", lambda s: s["seq"] > 10, STATE_TIMEOUT_S)
    sent = time.monotonic()
    rig.process.send_signal(signal.SIGTERM)
    code = rig.process.wait(timeout=10)
    took_s = time.monotonic() - sent
    time.sleep(0.2)  # the drainer's last read
    assert code == 0, rig.stderr()
    print(f"SIGTERM to exit: {took_s:.3f} s")
    assert took_s < 1.5, took_s  # 1 s asked; slack for a loaded 2-core CI machine
    messages = notify.messages()
    joined = "\n".join(messages)
    assert "READY=1" in joined and "STOPPING=1" in joined
    assert sum("WATCHDOG=1" in m for m in messages) >= 2  # every 0.2 s, from the tick itself
    assert joined.index("READY=1") < joined.index("STOPPING=1")
    assert "stopped" in rig.stderr()
    # What the daemon left on the bus, read back over the bus: wheels at zero with their torque off.
    link = MotorLink(rig.motor_port, 1_000_000, latency_timer_s=0.001)
    link.open()
    try:
        motors = config.loads("robot: {id: x}\n").motors
        for wheel in WHEELS:
            motor_id = getattr(motors.wheels, wheel).id
            assert link.read(motor_id, REGISTERS["goal_velocity"]) == 0, wheel
            assert link.read(motor_id, REGISTERS["torque_enable"]) == 0, wheel
    finally:
        link.close()


@pytest.mark.timeout(150)
def test_a_killed_simulator_is_a_lost_device_and_past_device_lost_exit_s_the_daemon_exits_1_with_the_reason(
    tmp_path: Path,
) -> None:
    listener = Notify(tmp_path / "notify.sock")
    env = {"NOTIFY_SOCKET": listener.path, "WATCHDOG_USEC": "400000"}
    try:
        with (
            simulator(tmp_path, "lost") as sim,
            daemon(tmp_path, sim, "daemon: {device_lost_exit_s: 2.0}\n", env=env) as run,
        ):
            run.wait_for("state", lambda s: s["seq"] > 10, STATE_TIMEOUT_S)
            sim.stop()  # both ptys vanish, as when the USB hub is pulled
            lost = run.messages.wait_for(
                "state", lambda s: "motors.lost" in s["faults"] or "imu.lost" in s["faults"], REACT_TIMEOUT_S
            )
            assert lost["wheels"]["left"] == 0.0 or "imu.lost" in lost["faults"]
            code = run.process.wait(timeout=30)
            stderr = run.stderr()
        time.sleep(0.2)  # the notify drainer's last read
        assert code == 1, stderr  # not 2: the unit's Restart=on-failure restarts it
        assert "has been gone for" in stderr and "device_lost_exit_s" in stderr
        assert "Traceback" not in stderr and stderr.count("\n") < 60, stderr  # a line per event, not a flood
        messages = listener.messages()
        assert "STOPPING=1" in "\n".join(messages)
        assert not any(
            "WATCHDOG=1" in m for m in messages[messages.index(next(m for m in messages if "STOPPING=1" in m)) :]
        )
    finally:
        listener.close()
