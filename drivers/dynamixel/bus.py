"""The GOAT robot's motor bus: four XM430-W350 wheels (velocity mode) and two winches (extended position).

Per control tick the daemon calls :meth:`DynamixelBus.read` and :meth:`DynamixelBus.write_wheels`, which cost
exactly one read transaction (a Fast Sync Read of the present current/velocity/position block of all six motors,
or a Sync Read where a motor's firmware predates Fast Sync Read) and one Sync Write of the four goal velocities.
Everything else (bring-up, health, reboot, watchdog recovery) happens off that path or only when something
has gone wrong.

Failure handling, all bounded:

* a failed read is retried ``settings.retries`` times; then, in Fast Sync Read mode, one Sync Read is tried
  (repeated fast-only failures switch the bus to Sync Read for good); then every motor is pinged once so the
  error names the silent ones. Each attempt waits at most its reply's wire time + 2 latency-timer periods +
  ``settings.reply_margin_s`` (:mod:`drivers.dynamixel.port`), about 7-8 ms at 1 Mbit/s with a 1 ms latency
  timer and the default 4 ms margin;
* after a lost or garbled reply the link resynchronises before its next request (flush, then wait for a quiet
  line: :meth:`~drivers.dynamixel.link.MotorLink.transaction`), so a late reply is never taken for a newer
  one and normal reads resume by themselves as soon as the motors answer again;
* a reply carrying the hardware-alert bit makes the driver read Hardware Error Status and raise
  :class:`~drivers.errors.MotorHardwareError` (the alert is not a failed read: register 70 stays readable);
* a tripped Bus Watchdog (wheels stopped and goal writes refused after a silence on the bus) is looked for after
  any silence of 3/4 of its period, and re-armed before the next goal write.

Threading: dynamixel-sdk has no locking, and neither has this class. Every method must be called from the one
thread that owns the bus (the daemon's bus worker); the event loop never touches it directly.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from functools import partial
from typing import TypeVar

from drivers.dynamixel.control_table import (
    ALERT_BIT,
    BUS_WATCHDOG_UNIT_S,
    FAST_SYNC_READ_MIN_FIRMWARE,
    PRESENT_BLOCK_ADDRESS,
    PRESENT_BLOCK_SIZE,
    REGISTERS,
    VOLTAGE_UNIT_V,
    OperatingMode,
    hardware_error_names,
    status_error_name,
)
from drivers.dynamixel.counters import BusCounters
from drivers.dynamixel.link import MotorLink, PortHandlerFactory, Reply
from drivers.dynamixel.settings import MotorsSettings
from drivers.dynamixel.units import PresentValues, WheelGeometry, WinchGeometry, velocity_units
from drivers.errors import (
    MotorCorruptReply,
    MotorError,
    MotorHardwareError,
    MotorModelError,
    MotorNoReply,
    MotorStatusError,
    PortError,
)
from drivers.interfaces import WHEELS, WINCHES, MotorBus, MotorHealth, MotorSample

log = logging.getLogger(__name__)

_T = TypeVar("_T")

FAST_FAILURES_BEFORE_FALLBACK = 3
"""Consecutive reads that failed as Fast Sync Read but succeeded as Sync Read before the bus gives up on the
fast form (the ROBOTIS ROS 2 driver does the same)."""

WATCHDOG_SUSPECT_FRACTION = 0.75
"""A silence on the bus this fraction of the Bus Watchdog period makes the next goal write check for a trip
(with margin: the motor's clock is not ours). Every per-tick read feeds the watchdogs, so a control loop
running faster than this never pays for the check."""

REBOOT_TIMEOUT_S = 2.0
"""How long a rebooted motor may take to answer pings again."""
_REBOOT_POLL_S = 0.02

_LOST = (MotorNoReply, MotorCorruptReply)
"""Failures of the line, worth another attempt. A status error is the motor's considered answer and is
retried only in the per-tick read (where a garbled request makes it answer "CRC error"); a hardware error or a
vanished port is never retried."""
_READ_RETRYABLE = (*_LOST, MotorStatusError)

_R = REGISTERS


class DynamixelBus(MotorBus):
    """:class:`~drivers.interfaces.MotorBus` on a Dynamixel Protocol 2.0 bus through dynamixel-sdk."""

    def __init__(self, settings: MotorsSettings, *, port_handler_factory: PortHandlerFactory | None = None) -> None:
        """``port_handler_factory`` builds the SDK port handler for a path; None uses
        :class:`~drivers.dynamixel.port.LowLatencyPortHandler` sized by ``settings.latency_timer_s``."""
        self.settings = settings
        self.counters = BusCounters()
        self._link = MotorLink(
            settings.port,
            settings.baudrate,
            latency_timer_s=settings.latency_timer_s,
            reply_margin_s=settings.reply_margin_s,
            port_handler_factory=port_handler_factory,
            counters=self.counters,
        )
        wheels, winches = settings.wheels, settings.winches
        self._wheels = tuple(
            WheelGeometry(getattr(wheels, name).id, getattr(wheels, name).sign, wheels.radius_m) for name in WHEELS
        )
        self._winches = tuple(
            WinchGeometry(w.id, w.sign, winches.spool_radius_m, w.zero_position_rad, w.zero_length_m)
            for w in (getattr(winches, name) for name in WINCHES)
        )
        self._names = {g.motor_id: f"wheel.{n}" for g, n in zip(self._wheels, WHEELS, strict=True)}
        self._names |= {g.motor_id: f"winch.{n}" for g, n in zip(self._winches, WINCHES, strict=True)}
        self.motor_ids: tuple[int, ...] = tuple(self._names)
        if len(set(self.motor_ids)) != len(WHEELS) + len(WINCHES):
            raise ValueError(f"motor IDs must be distinct, got {self.motor_ids}")
        self._wheel_ids = tuple(g.motor_id for g in self._wheels)
        self._velocity_limit = velocity_units(wheels.velocity_limit_rad_s)
        self._watchdog_units = round(settings.bus_watchdog_s / BUS_WATCHDOG_UNIT_S)
        self._firmware: dict[int, int] = {}
        self._fast = True
        self._fast_failures = 0
        # The SDK groups only hold references to the port handler, so they can exist before the port opens.
        self._wheel_writer = self._link.sync_writer(_R["goal_velocity"], self._wheel_ids)
        self._winch_writer = self._link.sync_writer(_R["goal_position"], [g.motor_id for g in self._winches])
        self._watchdog_may_have_tripped = False
        self._open = False

    # --- MotorBus -------------------------------------------------------------------------------------------

    def open(self) -> None:
        if self._open:
            return
        self._link.open()
        configured: list[int] = []
        try:
            for motor_id in self.motor_ids:
                self._bring_up(motor_id)
                configured.append(motor_id)
        except BaseException:
            # Leave no half-configured robot behind: release what already has torque, as close() would.
            self._stop_and_release(configured)
            raise
        old = {i: v for i, v in self._firmware.items() if v < FAST_SYNC_READ_MIN_FIRMWARE}
        self._fast = not old
        if old:
            log.info("firmware below %d on %s: reading with Sync Read", FAST_SYNC_READ_MIN_FIRMWARE, old)
        # The watchdogs started counting during bring-up, and the first tick may come much later.
        self._watchdog_may_have_tripped = True
        self._open = True

    def read(self) -> MotorSample:
        self._require_open()
        self._note_bus_silence()
        failure: MotorError | None = None
        for attempt in range(1 + self.settings.retries):
            if attempt:
                self.counters.retries += 1
            try:
                replies = self._read_present()
                break
            except _READ_RETRYABLE as exc:
                failure = exc
        else:
            assert failure is not None
            replies = self._recover_read(failure)
        t_s = time.monotonic()
        self._raise_on_alert(replies)
        present = {i: PresentValues.from_block(r.data) for i, r in replies.items()}
        return MotorSample(
            t_s=t_s,
            wheels=tuple(g.state(present[g.motor_id]) for g in self._wheels),
            winches=tuple(g.state(present[g.motor_id]) for g in self._winches),
        )

    def write_wheels(self, velocities_m_s: Sequence[float]) -> None:
        self._require_open()
        if len(velocities_m_s) != len(self._wheels):
            raise ValueError(f"expected {len(self._wheels)} wheel velocities, got {len(velocities_m_s)}")
        goals = [g.goal_units(v, self._velocity_limit) for g, v in zip(self._wheels, velocities_m_s, strict=True)]
        self._note_bus_silence()
        if self._watchdog_may_have_tripped:
            self._rearm_tripped_watchdogs()
            self._watchdog_may_have_tripped = False
        self._wheel_writer.write(goals)

    def write_winches(self, tendon_lengths_m: Sequence[float]) -> None:
        self._require_open()
        if len(tendon_lengths_m) != len(self._winches):
            raise ValueError(f"expected {len(self._winches)} tendon lengths, got {len(tendon_lengths_m)}")
        self._winch_writer.write(
            [g.goal_units(length) for g, length in zip(self._winches, tendon_lengths_m, strict=True)]
        )

    def health(self) -> tuple[MotorHealth, ...]:
        self._require_open()
        report = []
        for motor_id in self.motor_ids:
            status = self._read(motor_id, "hardware_error_status")
            volts = self._read(motor_id, "present_input_voltage")
            celsius = self._read(motor_id, "present_temperature")
            report.append(
                MotorHealth(
                    motor_id=motor_id,
                    name=self._names[motor_id],
                    temperature_c=float(celsius),
                    input_voltage_v=volts * VOLTAGE_UNIT_V,
                    hardware_error=hardware_error_names(status),
                )
            )
        return tuple(report)

    def reboot(self, motor_id: int) -> None:
        self._require_open()
        if motor_id not in self._names:
            raise ValueError(f"motor {motor_id} is not on this bus (configured: {self.motor_ids})")
        self._retrying(lambda: self._link.reboot(motor_id))
        deadline = time.monotonic() + REBOOT_TIMEOUT_S
        while True:
            try:
                self._link.ping(motor_id)
                break
            except _LOST:
                if time.monotonic() > deadline:
                    raise MotorNoReply(motor_id, f"silent for {REBOOT_TIMEOUT_S} s after reboot") from None
                time.sleep(_REBOOT_POLL_S)
        self._bring_up(motor_id)
        log.info("motor %d (%s) rebooted and configured", motor_id, self._names[motor_id])

    def close(self) -> None:
        if not self._open:
            return
        self._open = False
        self._stop_and_release(self.motor_ids)

    # --- diagnostics ----------------------------------------------------------------------------------------

    @property
    def uses_fast_sync_read(self) -> bool:
        """Whether the per-tick read is a Fast Sync Read (False: Sync Read, for old firmware or after failures)."""
        return self._fast

    @property
    def firmware_versions(self) -> dict[int, int]:
        """Firmware version of each motor, as read at bring-up."""
        return dict(self._firmware)

    # --- bring-up -------------------------------------------------------------------------------------------

    def _bring_up(self, motor_id: int) -> None:
        """Identify one motor, refuse it if it is the wrong model or faulted, then configure it."""
        model = self._retrying(lambda: self._link.ping(motor_id))
        allowed = self.settings.allowed_model_numbers
        if model not in allowed:
            raise MotorModelError(
                motor_id, f"model number {model} found, expected {' or '.join(str(m) for m in allowed)}"
            )
        self._firmware[motor_id] = self._read(motor_id, "firmware_version")
        status = self._read(motor_id, "hardware_error_status")
        if status:
            raise MotorHardwareError(motor_id, status, hardware_error_names(status))
        self._configure(motor_id)

    def _configure(self, motor_id: int) -> None:
        # EEPROM fields (mode, return delay, velocity limit) are writable only with torque off.
        self._torque(motor_id, on=False)
        self._write(motor_id, "return_delay_time", 0)
        if motor_id in self._wheel_ids:
            self._write(motor_id, "operating_mode", OperatingMode.VELOCITY)
            self._write(motor_id, "velocity_limit", self._velocity_limit)
            self._write(motor_id, "goal_velocity", 0)
            # Zero first: it clears a tripped watchdog (-1), which otherwise keeps refusing goal writes.
            self._write(motor_id, "bus_watchdog", 0)
            self._write(motor_id, "bus_watchdog", self._watchdog_units)
        else:
            self._write(motor_id, "operating_mode", OperatingMode.EXTENDED_POSITION)
            # Hold where the winch is, so enabling torque does not jerk the frame to a stale goal.
            here = self._read(motor_id, "present_position")
            self._write(motor_id, "goal_position", here)
        self._torque(motor_id, on=True)

    def _torque(self, motor_id: int, *, on: bool) -> None:
        self._write(motor_id, "torque_enable", int(on))

    def _read(self, motor_id: int, register: str) -> int:
        return self._retrying(lambda: self._link.read(motor_id, _R[register]))

    def _write(self, motor_id: int, register: str, value: int) -> None:
        self._retrying(lambda: self._link.write(motor_id, _R[register], value))

    # --- per-tick read --------------------------------------------------------------------------------------

    def _read_present(self) -> dict[int, Reply]:
        read = self._link.fast_sync_read if self._fast else self._link.sync_read
        replies = read(self.motor_ids, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
        if self._fast:
            self._fast_failures = 0
        for motor_id, reply in replies.items():
            reason = status_error_name(reply.error)
            if reason is not None:
                self.counters.errors[MotorStatusError.__name__] += 1
                raise MotorStatusError(motor_id, reply.error, [f"{reason} on the present-state read"])
        return replies

    def _recover_read(self, failure: MotorError) -> dict[int, Reply]:
        """After every attempt failed: try the plain Sync Read, else find and name the silent motors."""
        if self._fast:
            try:
                replies = self._link.sync_read(self.motor_ids, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
            except _READ_RETRYABLE as exc:
                failure = exc  # names each motor whose own status packet failed, unlike the shared fast reply
            else:
                # Every motor answers one at a time but not together: a firmware or timing problem with the
                # fast form, not a dead motor.
                self._fast_failures += 1
                if self._fast_failures >= FAST_FAILURES_BEFORE_FALLBACK:
                    self._fast = False
                    self.counters.fast_to_sync_fallbacks += 1
                    log.warning(
                        "Fast Sync Read failed %d reads in a row (%s): using Sync Read", self._fast_failures, failure
                    )
                return replies
        silent = []
        for motor_id in self.motor_ids:
            try:
                self._link.ping(motor_id)
            except MotorNoReply:
                silent.append(motor_id)
            except MotorCorruptReply:
                pass  # it answered, if badly
        if silent:
            raise MotorNoReply(silent, f"silent to ping after the present-state read failed ({failure})") from failure
        raise failure

    def _raise_on_alert(self, replies: dict[int, Reply]) -> None:
        faulted = [i for i, r in replies.items() if r.error & ALERT_BIT]
        for motor_id in faulted:
            status = self._read(motor_id, "hardware_error_status")
            if status:
                self.counters.errors[MotorHardwareError.__name__] += 1
                raise MotorHardwareError(motor_id, status, hardware_error_names(status))

    # --- recovery helpers -----------------------------------------------------------------------------------

    def _note_bus_silence(self) -> None:
        """Remember when the bus has been quiet long enough for the wheels' watchdogs to have tripped."""
        silent_s = time.monotonic() - self._link.last_transaction_s
        if silent_s > WATCHDOG_SUSPECT_FRACTION * self.settings.bus_watchdog_s:
            self._watchdog_may_have_tripped = True

    def _rearm_tripped_watchdogs(self) -> None:
        for motor_id in self._wheel_ids:
            if self._read(motor_id, "bus_watchdog") == -1:
                log.warning("motor %d (%s): bus watchdog had tripped; re-arming", motor_id, self._names[motor_id])
                self._write(motor_id, "bus_watchdog", 0)
                self._write(motor_id, "bus_watchdog", self._watchdog_units)
                self.counters.watchdog_rearms += 1

    def _retrying(self, transaction: Callable[[], _T]) -> _T:
        """Run one single-motor transaction with the configured number of extra attempts."""
        for attempt in range(self.settings.retries):
            try:
                return transaction()
            except _LOST:
                self.counters.retries += 1
                log.debug("transaction failed (attempt %d), retrying", attempt + 1, exc_info=True)
        return transaction()

    def _stop_and_release(self, motor_ids: Sequence[int]) -> None:
        """Zero the wheels' goals, drop torque (winches per configuration) and close the port; never raises."""
        wheels = [i for i in self._wheel_ids if i in motor_ids]
        released = wheels + [
            g.motor_id
            for g in self._winches
            if g.motor_id in motor_ids and not self.settings.winches.keep_torque_on_close
        ]
        try:
            if wheels:
                self._best_effort("stop the wheels", partial(self._wheel_writer.write, [0] * len(self._wheels)))
            for motor_id in released:
                self._best_effort(f"release motor {motor_id}", partial(self._torque, motor_id, on=False))
        finally:
            self._link.close()

    def _best_effort(self, what: str, action: Callable[[], object]) -> None:
        try:
            action()
        except (MotorError, PortError) as exc:
            log.warning("could not %s: %s", what, exc)

    def _require_open(self) -> None:
        if not self._open or not self._link.is_open:
            raise PortError(f"{self.settings.port}: motor bus is not open")
