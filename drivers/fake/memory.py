"""In-memory fakes of the two hardware interfaces: a :class:`MotorBus` and an :class:`Imu` with no port.

The pty emulators (drivers.fake.xm430, drivers.fake.mti) speak the real bytes to the real drivers. These stand in
for the drivers themselves, as python-can's virtual bus stands in for a CAN interface: code above the driver
boundary (the daemon's scheduler and controller) runs against them in a test's own process. They have no thread
of their own and no timing of their own, so they do the same thing on every run, and they are scripted: a test
says what the next call does (take a given time, time out, raise a driver error, report a hardware error, block
the bus, let the IMU go stale) and reads back every call and every goal that reached the motors.

Time comes from outside: both take a ``clock`` (monotonic seconds, ``time.monotonic`` by default) for their
timestamps, and the bus a ``sleep`` through which a slow call takes its time (``time.sleep`` by default; a
virtual clock's in a test that moves time itself). Failures are the real driver errors (drivers.errors), so
the code under test handles them as it handles the real drivers'. A lock guards the script and the records: a
test may script while a worker thread calls.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, Literal, get_args

from drivers.dynamixel.control_table import hardware_error_names
from drivers.dynamixel.counters import BusCounters
from drivers.dynamixel.settings import MotorsSettings
from drivers.errors import CommandError, DriverError, ImuNoAnswer, MotorNoReply, PortError
from drivers.interfaces import Imu, ImuSample, ImuStats, MotorBus, MotorHealth, MotorSample, WheelState, WinchState
from goatd.base.layout import WHEELS, WINCHES

Op = Literal["read", "write_wheels", "write_winches", "health", "reboot"]
"""The bus calls a test can script."""
OPS: Final[tuple[Op, ...]] = get_args(Op)
HOLD_LIMIT_S: Final = 30.0
"""A held bus gives up after this long (PortError), so a test that forgets to release it fails, not hangs."""
TEMPERATURE_C: Final = 35.0
INPUT_VOLTAGE_V: Final = 12.0


@dataclass(frozen=True, slots=True)
class BusCall:
    """One call the bus served, in order."""

    op: str
    """open, read, write_wheels, write_winches, health, reboot or close."""
    args: tuple[object, ...]
    t_s: float
    """The clock when the call began."""
    error: DriverError | None = None
    """What it raised (None: it succeeded)."""


@dataclass(frozen=True, slots=True)
class _Action:
    seconds: float
    error: DriverError | None


class MemoryMotorBus(MotorBus):
    """Four wheels and two winches in memory; a wheel reads back its goal (clamped to the motors' limit) while its
    torque is on, a winch its goal length. Motor IDs and roles come from ``settings`` (``cfg.motors``)."""

    def __init__(
        self,
        settings: MotorsSettings | None = None,
        *,
        tendon_m: Sequence[float] = (1.0, 1.0),
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        """``tendon_m``: where the tendons start (WINCHES order, m)."""
        self.settings = settings if settings is not None else MotorsSettings()
        self.counters = BusCounters()
        self._clock = clock
        self._sleep = sleep
        wheels, winches = self.settings.wheels, self.settings.winches
        self.wheel_ids: tuple[int, ...] = tuple(getattr(wheels, name).id for name in WHEELS)
        self.winch_ids: tuple[int, ...] = tuple(getattr(winches, name).id for name in WINCHES)
        self.motor_ids: tuple[int, ...] = self.wheel_ids + self.winch_ids
        self._names = {i: f"wheel.{n}" for i, n in zip(self.wheel_ids, WHEELS, strict=True)}
        self._names |= {i: f"winch.{n}" for i, n in zip(self.winch_ids, WINCHES, strict=True)}
        self.speed_limit_m_s = wheels.velocity_limit_rad_s * wheels.radius_m
        self._lock = threading.Lock()
        self._script: dict[str, deque[_Action]] = {op: deque() for op in OPS}
        self._released = threading.Event()
        self._released.set()
        self.is_open = False
        self.wheel_goal_m_s: tuple[float, ...] = (0.0,) * len(WHEELS)
        self.winch_goal_m: tuple[float, ...] = tuple(float(v) for v in tendon_m)
        self.torque: dict[int, bool] = dict.fromkeys(self.motor_ids, False)
        self.hardware_error: dict[int, int] = dict.fromkeys(self.motor_ids, 0)
        """Hardware Error Status bits of each motor (0: healthy); cleared only by a reboot."""
        self.calls: list[BusCall] = []
        self.wheel_writes: list[tuple[float, ...]] = []
        """Every set of wheel goals that reached the motors (m/s, WHEELS order, as given), close()'s zeros too."""
        self.winch_writes: list[tuple[float, ...]] = []
        """Every set of winch goals that reached the motors (m, WINCHES order)."""
        self.torque_writes: list[tuple[int, bool]] = []
        """Every torque change, (motor ID, on): bring-up, close, a reboot, and a motor's own drop on a hardware
        error."""
        self.reboots: list[int] = []
        """Motors rebooted, in order."""
        self.unplugged = False
        """The adapter is gone: every call raises PortError, open() included, until :meth:`plug_in`."""

    # --- the script -------------------------------------------------------------------------------------------

    def slow_next(self, op: Op, seconds: float, *, count: int = 1) -> None:
        """The next ``count`` calls of ``op`` take ``seconds`` (through ``sleep``) before doing their work."""
        self._queue(op, _Action(seconds, None), count)

    def fail_next(self, op: Op, error: DriverError | None = None, *, count: int = 1) -> None:
        """The next ``count`` calls of ``op`` raise ``error`` and change nothing; by default MotorNoReply naming
        the motors the call addresses, as the real bus raises for a lost reply."""
        self._queue(op, _Action(0.0, error if error is not None else self._no_reply(op)), count)

    def time_out_next_read(self, *, count: int = 1) -> None:
        """The next ``count`` reads spend the whole ``read_budget_s`` and then raise MotorNoReply, as the real bus
        does when no motor answers within its retries."""
        self._queue("read", _Action(self.settings.read_budget_s, self._no_reply("read")), count)

    def set_hardware_error(self, motor_id: int, bits: int) -> None:
        """Raise Hardware Error Status bits (register 70: 0x04 overheating, 0x20 overload, ...): the motor drops
        its torque and reports the error in every read until it is rebooted."""
        self._known(motor_id)
        with self._lock:
            self.hardware_error[motor_id] |= bits
            if bits:
                self._set_torque(motor_id, False)

    def unplug(self) -> None:
        """The USB adapter vanishes: every call from now on raises PortError (as the real bus does on a vanished
        port), and so does open(), until :meth:`plug_in`. The motors stay powered, so they keep running their
        last goals until their Bus Watchdog (:meth:`trip_bus_watchdog`) stops them."""
        with self._lock:
            self.unplugged = True

    def plug_in(self) -> None:
        """The adapter is back: the port opens again (bring-up, as after a re-plug)."""
        with self._lock:
            self.unplugged = False

    def trip_bus_watchdog(self) -> None:
        """The wheels' Bus Watchdog fires after a silence on the bus: every wheel stops (its goal is zeroed)."""
        with self._lock:
            self.wheel_goal_m_s = (0.0,) * len(WHEELS)

    def hold(self) -> None:
        """The bus goes busy: every call from now on blocks until :meth:`release` (a port stuck in the kernel).
        For a worker on another thread; a call on the test's own thread would wait out HOLD_LIMIT_S."""
        self._released.clear()

    def release(self) -> None:
        """Let held calls go on."""
        self._released.set()

    def count(self, op: str, *, failed: bool | None = None) -> int:
        """Calls of ``op`` so far (``failed``: only those that raised, or only those that did not)."""
        with self._lock:
            return sum(1 for c in self.calls if c.op == op and (failed is None or (c.error is not None) == failed))

    # --- MotorBus ---------------------------------------------------------------------------------------------

    def open(self) -> None:
        with self._lock:
            if self.unplugged:
                error = PortError(f"{self.settings.port}: no such device (unplugged)")
                self._record("open", (), self._clock(), error)
                raise error
            if self.is_open:
                return
            self.is_open = True
            self.wheel_goal_m_s = (0.0,) * len(WHEELS)  # bring-up writes a zero goal velocity, as the real bus
            for motor_id in self.motor_ids:
                self._set_torque(motor_id, not self.hardware_error[motor_id])
            self._record("open", (), self._clock())

    def read(self) -> MotorSample:
        t_s = self._begin("read", ())
        with self._lock:
            on = [self.torque[i] for i in self.wheel_ids]
            wheels = tuple(
                WheelState(velocity_m_s=self._clamp(v) if t else 0.0, current_a=0.0)
                for v, t in zip(self.wheel_goal_m_s, on, strict=True)
            )
            winches = tuple(
                WinchState(tendon_length_m=v, tendon_rate_m_s=0.0, current_a=0.0) for v in self.winch_goal_m
            )
            faulted = tuple(
                (i, hardware_error_names(self.hardware_error[i])) for i in self.motor_ids if self.hardware_error[i]
            )
            sample = MotorSample(t_s=self._clock(), wheels=wheels, winches=winches, hardware_errors=faulted)
            self._record("read", (), t_s)
        return sample

    def write_wheels(self, velocities_m_s: Sequence[float]) -> None:
        goals = tuple(float(v) for v in velocities_m_s)
        t_s = self._begin("write_wheels", (goals,))
        with self._lock:
            problem = self._goal_problem(goals, len(WHEELS), "wheel velocities")
            if problem is not None:
                # As the real bus: whatever the caller meant, the last goal must not keep running.
                self._set_wheels((0.0,) * len(WHEELS))
                error = CommandError(f"{problem}; wheels stopped")
                self._record("write_wheels", (goals,), t_s, error)
                raise error
            self._set_wheels(goals)
            self._record("write_wheels", (goals,), t_s)

    def write_winches(self, tendon_lengths_m: Sequence[float]) -> None:
        goals = tuple(float(v) for v in tendon_lengths_m)
        t_s = self._begin("write_winches", (goals,))
        with self._lock:
            problem = self._goal_problem(goals, len(WINCHES), "tendon lengths")
            if problem is not None:
                error = CommandError(problem)
                self._record("write_winches", (goals,), t_s, error)
                raise error
            self.winch_goal_m = goals
            self.winch_writes.append(goals)
            self._record("write_winches", (goals,), t_s)

    def health(self, motor_ids: Sequence[int] | None = None) -> tuple[MotorHealth, ...]:
        wanted = self.motor_ids if motor_ids is None else tuple(i for i in self.motor_ids if i in set(motor_ids))
        for motor_id in motor_ids or ():
            self._known(motor_id)
        t_s = self._begin("health", (wanted,))
        with self._lock:
            report = tuple(
                MotorHealth(
                    motor_id=i,
                    name=self._names[i],
                    temperature_c=TEMPERATURE_C,
                    input_voltage_v=INPUT_VOLTAGE_V,
                    hardware_error=hardware_error_names(self.hardware_error[i]),
                )
                for i in wanted
            )
            self._record("health", (wanted,), t_s)
        return report

    def reboot(self, motor_id: int) -> None:
        self._known(motor_id)
        t_s = self._begin("reboot", (motor_id,))
        with self._lock:
            self.hardware_error[motor_id] = 0
            self._set_torque(motor_id, True)
            self.reboots.append(motor_id)
            self._record("reboot", (motor_id,), t_s)

    def close(self) -> None:
        with self._lock:
            if not self.is_open:
                return
            self.is_open = False
            if self.unplugged:  # nothing reaches the motors; the real bus logs that and releases the port
                self._record("close", (), self._clock(), PortError(f"{self.settings.port}: unplugged"))
                return
            self._set_wheels((0.0,) * len(WHEELS))
            released = self.wheel_ids if self.settings.winches.keep_torque_on_close else self.motor_ids
            for motor_id in released:
                self._set_torque(motor_id, False)
            self._record("close", (), self._clock())

    # --- inside -----------------------------------------------------------------------------------------------

    def _queue(self, op: Op, action: _Action, count: int) -> None:
        if op not in OPS:
            raise ValueError(f"no bus call {op!r} to script (expected one of {OPS})")
        with self._lock:
            self._script[op].extend([action] * count)

    def _begin(self, op: Op, args: tuple[object, ...]) -> float:
        """A call's common start: the port must be open; a held bus blocks; a scripted action takes its time
        and raises its error."""
        with self._lock:
            t_s = self._clock()
            if self.unplugged:
                error: DriverError = PortError(f"{self.settings.port}: device disconnected (unplugged)")
                self._record(op, args, t_s, error)
                raise error
            if not self.is_open:
                error = PortError(f"{self.settings.port}: motor bus is not open")
                self._record(op, args, t_s, error)
                raise error
            action = self._script[op].popleft() if self._script[op] else None
        if not self._released.wait(HOLD_LIMIT_S):
            error = PortError(f"{self.settings.port}: held for more than {HOLD_LIMIT_S:g} s")
            with self._lock:
                self._record(op, args, t_s, error)
            raise error
        if action is not None and action.seconds > 0.0:
            self._sleep(action.seconds)
        if action is not None and action.error is not None:
            with self._lock:
                self._record(op, args, t_s, action.error)
            raise action.error
        return t_s

    def _record(self, op: str, args: tuple[object, ...], t_s: float, error: DriverError | None = None) -> None:
        # The lock is held by the caller.
        self.calls.append(BusCall(op, args, t_s, error))
        self.counters.transactions += 1
        if error is not None:
            self.counters.errors[type(error).__name__] += 1

    def _set_wheels(self, goals: tuple[float, ...]) -> None:
        self.wheel_goal_m_s = goals
        self.wheel_writes.append(goals)

    def _set_torque(self, motor_id: int, on: bool) -> None:
        if self.torque[motor_id] != on:
            self.torque[motor_id] = on
            self.torque_writes.append((motor_id, on))

    def _clamp(self, v: float) -> float:
        return max(-self.speed_limit_m_s, min(self.speed_limit_m_s, v))

    def _no_reply(self, op: Op) -> MotorNoReply:
        addressed = {"write_winches": self.winch_ids, "write_wheels": self.wheel_ids}.get(op, self.motor_ids)
        return MotorNoReply(addressed, "no status packet (scripted)")

    def _known(self, motor_id: int) -> None:
        if motor_id not in self._names:
            raise ValueError(f"motor {motor_id} is not on this bus (configured: {self.motor_ids})")

    @staticmethod
    def _goal_problem(goals: tuple[float, ...], expected: int, what: str) -> str | None:
        if len(goals) != expected:
            return f"expected {expected} {what}, got {len(goals)}"
        if not all(math.isfinite(v) for v in goals):
            return f"{what} must be finite, got {list(goals)}"
        return None


class MemoryImu(Imu):
    """An IMU streaming at ``rate_hz`` on ``clock``: sample n arrives at ``start + n / rate_hz``, so the newest
    one is never older than a period, until the link goes :meth:`stale`. Readings are the attributes below
    (level and still by default); a test changes them between calls."""

    def __init__(self, *, rate_hz: float = 100.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.rate_hz = rate_hz
        self._clock = clock
        self._lock = threading.Lock()
        self.quaternion_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, 9.81)
        self.free_acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.rate_of_turn_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.status_word = 0
        self._start_errors: deque[DriverError] = deque()
        self._started_s: float | None = None
        self._frozen: int | None = None
        """The last sample's number while the link is silent; None while it streams."""
        self._lost = 0
        self._lost_since_s: float | None = None
        self.starts = 0
        self.closed = False
        self.reopens = 0

    # --- the script -------------------------------------------------------------------------------------------

    def fail_next_start(self, error: DriverError | None = None) -> None:
        """The next :meth:`start` raises ``error`` (default ImuNoAnswer, as a device that never acknowledges)."""
        with self._lock:
            self._start_errors.append(error if error is not None else ImuNoAnswer("no acknowledgement (scripted)"))

    def stale(self) -> None:
        """The link goes silent: no sample arrives from now on, and :meth:`latest` keeps the last one, ageing."""
        with self._lock:
            if self._frozen is None and self._started_s is not None:
                self._frozen = self._newest()

    def unplug(self) -> None:
        """The device vanishes: silent, as :meth:`stale`, and :attr:`lost_since_s` says since when (the real
        driver is then reopening its port)."""
        self.stale()
        with self._lock:
            if self._lost_since_s is None:
                self._lost_since_s = self._clock()

    def plug_in(self) -> None:
        """The device is back and streaming (the real driver reopened and configured it)."""
        with self._lock:
            if self._lost_since_s is not None:
                self._lost_since_s = None
                self.reopens += 1
        self.resume()

    @property
    def lost_since_s(self) -> float | None:
        return self._lost_since_s

    @property
    def error(self) -> DriverError | None:
        return None if self._lost_since_s is None else PortError("IMU link lost (unplugged)")

    def resume(self) -> None:
        """Samples arrive again; those the device sent meanwhile are lost (counted as counter gaps)."""
        with self._lock:
            if self._frozen is not None:
                self._lost += self._newest() - self._frozen
                self._frozen = None

    # --- Imu ----------------------------------------------------------------------------------------------------

    def start(self) -> None:
        with self._lock:
            if self._start_errors:
                raise self._start_errors.popleft()
            self.starts += 1
            self.closed = False
            self._started_s = self._clock()
            self._frozen = None
            self._lost = 0

    def latest(self) -> ImuSample | None:
        with self._lock:
            if self._started_s is None:
                return None
            n = self._newest() if self._frozen is None else self._frozen
            return ImuSample(
                t_s=self._started_s + n / self.rate_hz,
                packet_counter=n % 65536,
                sample_time_s=n / self.rate_hz,
                quaternion_wxyz=self.quaternion_wxyz,
                acceleration_m_s2=self.acceleration_m_s2,
                free_acceleration_m_s2=self.free_acceleration_m_s2,
                rate_of_turn_rad_s=self.rate_of_turn_rad_s,
                status_word=self.status_word,
            )

    def age_s(self, now_s: float | None = None) -> float:
        """Seconds since the newest sample arrived, on this IMU's clock (inf before the first)."""
        return super().age_s(self._clock() if now_s is None else now_s)

    def stats(self) -> ImuStats:
        with self._lock:
            if self._started_s is None:
                return ImuStats(frames=0, bad_checksums=0, resyncs=0, counter_gaps=0, rate_hz=0.0)
            n = self._newest() if self._frozen is None else self._frozen
            gaps = self._lost + (self._newest() - self._frozen if self._frozen is not None else 0)
            return ImuStats(
                frames=n + 1 - self._lost,
                bad_checksums=0,
                resyncs=0,
                counter_gaps=gaps,
                rate_hz=0.0 if self._frozen is not None else self.rate_hz,
                reopens=self.reopens,
            )

    def close(self) -> None:
        with self._lock:
            self._started_s = None
            self._frozen = None
            self.closed = True

    def _newest(self) -> int:
        # The lock is held and the IMU started.
        assert self._started_s is not None
        return max(0, math.floor((self._clock() - self._started_s) * self.rate_hz))
