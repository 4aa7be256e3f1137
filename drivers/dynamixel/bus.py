"""The GOAT robot's motor bus: four XM430-W350 wheels (velocity mode) and two winches (extended position).

Per control tick the daemon calls :meth:`DynamixelBus.read` and :meth:`DynamixelBus.write_wheels`, which cost
exactly one read transaction (a Fast Sync Read of the present current/velocity/position block of all six motors,
or a Sync Read where a motor's firmware predates Fast Sync Read) and one Sync Write of the four goal velocities.
Everything else (bring-up, health, reboot, watchdog recovery) happens off that path or only when something
has gone wrong.

Failure handling, all bounded:

* a failed read is retried up to ``settings.retries`` times; then, in Fast Sync Read mode, one Sync Read is tried
  (repeated fast-only failures switch the bus to Sync Read for good); then the motors are pinged so the error
  names the silent ones. All of it within ``settings.read_budget_s`` from the start of :meth:`~DynamixelBus.read`:
  a further step starts only if it can fail and still end by then (its reply timeout, plus the quiet line the
  link awaits after a failure). Each reply timeout is its wire time + 2 latency-timer periods +
  ``settings.reply_margin_s`` (:mod:`drivers.dynamixel.port`), about 6-7 ms at 1 Mbit/s with a 1 ms latency timer
  and the default 4 ms margin: the default 30 ms budget (a 20 Hz tick) allows one retry, while an 8 ms budget (for
  100 Hz) leaves a silent motor one attempt per tick; a Sync Read the budget left out is tried first on the next
  tick;
* motors that gave no reply are remembered: the per-tick read is still tried every tick (so a motor that answers
  again is noticed at once), but the diagnosis pings are repeated only every ``SILENT_RECHECK_S``; meanwhile
  :meth:`~DynamixelBus.read` raises :class:`~drivers.errors.MotorNoReply` naming the known-silent motors;
* after a lost or garbled reply the link resynchronises before its next request (flush, then wait for a quiet
  line: :meth:`~drivers.dynamixel.link.MotorLink.transaction`), so a late reply is never taken for a newer
  one and normal reads resume by themselves as soon as the motors answer again;
* a reply carrying the hardware-alert bit does not fail the read: the sample carries the motor's Hardware Error
  Status bits by name (:attr:`~drivers.interfaces.MotorSample.hardware_errors`), read from register 70 when the
  alert first appears and once a second while it stays. Bring-up refuses a faulted motor with
  :class:`~drivers.errors.MotorHardwareError`, and :meth:`~DynamixelBus.check_hardware` raises it on request;
* a tripped Bus Watchdog (wheels stopped and goal writes refused after a silence on the bus) is looked for after
  3/4 of its period without a transaction that reached every wheel (the per-tick read, the wheel Sync Write), and
  after :meth:`~DynamixelBus.health` and :meth:`~DynamixelBus.reboot`; it is re-armed before the next goal write
  (a motor known to be silent is skipped until it answers): the goals go out first, and again to the wheels
  re-armed, so a motor that cannot be asked never holds a write, a stop above all, back from the others;
* a command that is not finite (NaN, inf) is refused with :class:`~drivers.errors.CommandError`; a bad wheel
  command first sets every wheel's goal to zero, so the robot stops rather than keeps the last goal.

Winch calibration: ``zero_position_rad`` refers to the motor's multi-turn position, which a reboot drops to the
last turn. :meth:`~DynamixelBus.reboot` reads the position before and after and keeps the whole turns lost as a
software offset, so tendon lengths stay continuous. A power cycle of the motors (or of the whole robot) loses the
turn count with nothing to compare against: the winches then need calibrating again.

Threading: dynamixel-sdk has no locking, and neither has this class. Every method must be called from the one
thread that owns the bus (the daemon's bus worker); the event loop never touches it directly.
"""

from __future__ import annotations

import logging
import math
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
from drivers.dynamixel.geometry import WheelGeometry, WinchGeometry, turns_lost
from drivers.dynamixel.link import MotorLink, PortHandlerFactory
from drivers.dynamixel.protocol import Reply
from drivers.dynamixel.settings import MotorsSettings
from drivers.dynamixel.units import PresentValues, velocity_units
from drivers.errors import (
    CommandError,
    MotorCorruptReply,
    MotorError,
    MotorHardwareError,
    MotorModelError,
    MotorNoReply,
    MotorStatusError,
    PortError,
)
from drivers.interfaces import MotorBus, MotorHealth, MotorSample
from goatd.base.layout import WHEELS, WINCHES

log = logging.getLogger(__name__)

_T = TypeVar("_T")

FAST_FAILURES_BEFORE_FALLBACK = 3
"""Consecutive reads that failed as Fast Sync Read but succeeded as Sync Read before the bus gives up on the
fast form (the ROBOTIS ROS 2 driver does the same)."""

WATCHDOG_SUSPECT_FRACTION = 0.75
"""A silence towards the wheels this fraction of the Bus Watchdog period makes the next goal write check for a
trip (with margin: the motor's clock is not ours). Every per-tick read feeds the watchdogs, so a control loop
running faster than this never pays for the check."""

SILENT_RECHECK_S = 1.0
"""While the per-tick read fails only for motors already known silent, the motors are not pinged again to find
out who is silent; every this often they are (and the set of silent motors brought up to date). The read itself
is still tried every tick, so a motor that answers again is noticed at once."""

ALERT_REREAD_S = 1.0
"""While a motor's alert bit stays up, how often its Hardware Error Status is read again (bits may be added)."""
ALERT_UNREAD = ("hardware alert (Hardware Error Status not read yet)",)
"""What a sample reports for a motor whose alert is up but whose register 70 the read budget left unread."""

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
        self._sync_first = False
        """The last read ran out of budget before its Sync Read fallback: the next read starts with it."""
        # The SDK groups only hold references to the port handler, so they can exist before the port opens.
        self._wheel_writer = self._link.sync_writer(_R["goal_velocity"], self._wheel_ids)
        self._winch_writer = self._link.sync_writer(_R["goal_position"], [g.motor_id for g in self._winches])
        self._watchdog_may_have_tripped = False
        self._created_s = time.monotonic()
        self._silent: frozenset[int] = frozenset()
        self._silent_checked_s = -math.inf
        self._last_read_fast = True
        """When the motors were last pinged to find the silent ones."""
        self._alerts: dict[int, tuple[tuple[str, ...], float]] = {}
        """Motors whose replies carry the alert bit: Hardware Error Status names and when they were read."""
        self._turn_offsets = {g.motor_id: 0 for g in self._winches}
        self._last_positions: dict[int, int] = {}
        """Each winch's multi-turn position in the latest sample (motor units), for a reboot's turn count."""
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
        deadline_s = time.monotonic() + self.settings.read_budget_s
        replies = self._read_within(deadline_s)
        if self._silent:
            log.info("motors %s answer again", sorted(self._silent))
            self._set_silent(frozenset())
            self._watchdog_may_have_tripped = True  # theirs may have tripped while they were skipped
        t_s = time.monotonic()
        present = {i: PresentValues.from_block(r.data) for i, r in replies.items()}
        for g in self._winches:
            self._last_positions[g.motor_id] = present[g.motor_id].position
        return MotorSample(
            t_s=t_s,
            wheels=tuple(g.state(present[g.motor_id]) for g in self._wheels),
            winches=tuple(g.state(present[g.motor_id], self._turn_offsets[g.motor_id]) for g in self._winches),
            hardware_errors=self._note_alerts(replies, deadline_s),
        )

    def write_wheels(self, velocities_m_s: Sequence[float]) -> None:
        self._require_open()
        try:
            if len(velocities_m_s) != len(self._wheels):
                raise CommandError(f"expected {len(self._wheels)} wheel velocities, got {len(velocities_m_s)}")
            goals = [g.goal_units(v, self._velocity_limit) for g, v in zip(self._wheels, velocities_m_s, strict=True)]
        except CommandError as exc:
            # Whatever the caller meant, it is not the last goal still running: stop.
            try:
                self._send_wheel_goals([0] * len(self._wheels))
            except (MotorError, PortError) as stop_exc:
                raise CommandError(f"{exc}; stopping the wheels failed too: {stop_exc}") from stop_exc
            raise CommandError(f"{exc}; wheels stopped") from exc
        self._send_wheel_goals(goals)

    def write_winches(self, tendon_lengths_m: Sequence[float]) -> None:
        self._require_open()
        if len(tendon_lengths_m) != len(self._winches):
            raise CommandError(f"expected {len(self._winches)} tendon lengths, got {len(tendon_lengths_m)}")
        # Checked (in goal_units) before anything is sent: a refused command leaves both winches on their goals.
        goals = [
            g.goal_units(length, self._turn_offsets[g.motor_id])
            for g, length in zip(self._winches, tendon_lengths_m, strict=True)
        ]
        self._winch_writer.write(goals)

    def health(self, motor_ids: Sequence[int] | None = None) -> tuple[MotorHealth, ...]:
        self._require_open()
        wanted = self.motor_ids if motor_ids is None else [i for i in self.motor_ids if i in set(motor_ids)]
        unknown = set(motor_ids or ()) - set(self.motor_ids)
        if unknown:
            raise ValueError(f"motors {sorted(unknown)} are not on this bus (configured: {self.motor_ids})")
        report = []
        try:
            for motor_id in wanted:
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
        finally:
            # Single-motor traffic need not feed the wheels' watchdogs (they may count per motor: UNVERIFIED).
            self._watchdog_may_have_tripped = True
        return tuple(report)

    def reboot(self, motor_id: int) -> None:
        """Reboot one motor (clears a hardware error) and configure it again.

        For a winch the whole turns the reboot drops from its multi-turn position are kept as a software offset,
        so its tendon length carries on where it was (a power cycle, which this cannot see, needs a new
        calibration).
        """
        self._require_open()
        if motor_id not in self._names:
            raise ValueError(f"motor {motor_id} is not on this bus (configured: {self.motor_ids})")
        try:
            before = self._winch_position(motor_id) if motor_id in self._turn_offsets else None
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
            self._alerts.pop(motor_id, None)
            if motor_id in self._turn_offsets:
                self._restore_turns(motor_id, before)
        finally:
            self._watchdog_may_have_tripped = True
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

    @property
    def winch_turn_offsets(self) -> dict[int, int]:
        """Whole turns added to each winch's position register since bring-up (one entry per reboot's loss)."""
        return dict(self._turn_offsets)

    def check_hardware(self) -> None:
        """Read every motor's Hardware Error Status; raise :class:`~drivers.errors.MotorHardwareError` for the
        first one that is set. Several transactions: not for every tick (the per-tick sample reports alerts)."""
        self._require_open()
        try:
            for motor_id in self.motor_ids:
                # No second read to rule out a late one-byte reply: after any failed request the link resynchronises
                # with the motor before its next transaction (MotorLink._resynchronise).
                status = self._read(motor_id, "hardware_error_status")
                if status:
                    raise MotorHardwareError(motor_id, status, hardware_error_names(status))
        finally:
            self._watchdog_may_have_tripped = True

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

    def _read_within(self, deadline_s: float) -> dict[int, Reply]:
        """The present-state replies of every motor, with retries, fallback and diagnosis up to ``deadline_s``."""
        failure: MotorError | None = None
        tried_sync = self._fast and self._sync_first
        self._sync_first = False
        if tried_sync:
            try:
                return self._sync_fallback()
            except _READ_RETRYABLE as exc:
                failure = exc
        for _attempt in range(1 + self.settings.retries):
            if failure is not None:
                if not self._fits(deadline_s, self._read_cost_s(self._fast)):
                    break
                self.counters.retries += 1
            try:
                return self._group_read(fast=self._fast)
            except _READ_RETRYABLE as exc:
                failure = exc
        assert failure is not None
        return self._recover_read(failure, deadline_s, tried_sync=tried_sync)

    def _group_read(self, *, fast: bool) -> dict[int, Reply]:
        read = self._link.fast_sync_read if fast else self._link.sync_read
        self._last_read_fast = fast
        replies = read(self.motor_ids, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
        if fast:
            self._fast_failures = 0
        for motor_id, reply in replies.items():
            reason = status_error_name(reply.error)
            if reason is not None:
                self.counters.errors[MotorStatusError.__name__] += 1
                raise MotorStatusError(motor_id, reply.error, [f"{reason} on the present-state read"])
        return replies

    def _sync_fallback(self) -> dict[int, Reply]:
        """The Sync Read tried after Fast Sync Read failed; counts towards giving up on the fast form."""
        replies = self._group_read(fast=False)
        # Every motor answers one at a time but not together: a firmware or timing problem with the fast form,
        # not a dead motor.
        self._fast_failures += 1
        if self._fast_failures >= FAST_FAILURES_BEFORE_FALLBACK:
            self._fast = False
            self.counters.fast_to_sync_fallbacks += 1
            log.warning("Fast Sync Read failed %d reads in a row: using Sync Read", self._fast_failures)
        return replies

    def _recover_read(self, failure: MotorError, deadline_s: float, *, tried_sync: bool) -> dict[int, Reply]:
        """After the attempts failed: try the plain Sync Read, else find and name the silent motors."""
        # Nothing new (the same motors are still silent): no pings but once in a while.
        nothing_new = self._is_known_silence(failure) and time.monotonic() - self._silent_checked_s < SILENT_RECHECK_S
        if self._fast and not tried_sync:
            if self._fits(deadline_s, self._read_cost_s(fast=False)):
                try:
                    return self._sync_fallback()
                except _READ_RETRYABLE as exc:
                    failure = exc  # names each motor whose own status packet failed, unlike the shared fast reply
            else:
                self._sync_first = True
        # A Sync Read names every silent motor; a Fast Sync Read's reply stops at the first one.
        exact = not self._last_read_fast
        named = frozenset(failure.motor_ids) if isinstance(failure, MotorNoReply) else frozenset()
        if nothing_new:
            silent = named if exact else named | self._silent
        else:
            silent, exact = self._diagnose(failure, deadline_s, exact=exact)
        if exact:
            self._set_silent(silent)
        elif silent:  # keep what this read could not disprove
            self._set_silent(silent | self._silent)
        if silent:
            raise MotorNoReply(sorted(silent), f"silent after the present-state read failed ({failure})") from failure
        raise failure

    def _diagnose(self, failure: MotorError, deadline_s: float, *, exact: bool) -> tuple[frozenset[int], bool]:
        """The motors that do not answer: pinged while the budget lasts, the ones the failure names first; a
        motor left unpinged counts as silent if the failure says it gave no reply. Also whether every motor was
        pinged (the answer is then exact)."""
        named = failure.motor_ids if isinstance(failure, MotorNoReply) else ()
        silent: set[int] = set()
        pinged = 0
        for motor_id in (*named, *(i for i in self.motor_ids if i not in named)):
            if not self._fits(deadline_s, self._link.single_timeout_s()):
                if motor_id in named:
                    silent.add(motor_id)
                continue
            pinged += 1
            try:
                self._link.ping(motor_id)
            except MotorNoReply:
                silent.add(motor_id)
            except MotorCorruptReply:
                pass  # it answered, if badly
        if pinged:
            self._silent_checked_s = time.monotonic()
        return frozenset(silent), exact or pinged == len(self.motor_ids)

    def _read_cost_s(self, fast: bool) -> float:
        return self._link.group_read_timeout_s(len(self.motor_ids), PRESENT_BLOCK_SIZE, fast=fast)

    @staticmethod
    def _fits(deadline_s: float, cost_s: float) -> bool:
        return time.monotonic() + cost_s <= deadline_s

    def _is_known_silence(self, failure: MotorError) -> bool:
        """Whether the failure is only the silence of motors already known silent (nothing new to learn)."""
        return isinstance(failure, MotorNoReply) and bool(self._silent) and set(failure.motor_ids) <= self._silent

    def _set_silent(self, motor_ids: frozenset[int]) -> None:
        self._silent = motor_ids
        self.counters.silent_motors = motor_ids

    def _note_alerts(self, replies: dict[int, Reply], deadline_s: float) -> tuple[tuple[int, tuple[str, ...]], ...]:
        """Hardware Error Status of every motor whose reply carries the alert bit, read when the alert appears."""
        for motor_id, reply in replies.items():
            if not reply.error & ALERT_BIT:
                if self._alerts.pop(motor_id, None) is not None:
                    log.info("motor %d (%s): hardware alert cleared", motor_id, self._names[motor_id])
                continue
            known = self._alerts.get(motor_id)
            now_s = time.monotonic()
            if known is not None and now_s - known[1] < ALERT_REREAD_S:
                continue
            status = self._read_alert_status(motor_id, deadline_s)
            if status is None:
                if known is None:
                    self._alerts[motor_id] = (ALERT_UNREAD, -math.inf)  # read it on the next tick
                continue
            names = hardware_error_names(status)
            if known is None or known[0] != names:
                self.counters.errors[MotorHardwareError.__name__] += 1
                log.warning("motor %d (%s): hardware error: %s", motor_id, self._names[motor_id], ", ".join(names))
            self._alerts[motor_id] = (names, now_s)
        return tuple(
            (motor_id, self._alerts[motor_id][0])
            for motor_id in self.motor_ids
            if motor_id in self._alerts and self._alerts[motor_id][0]
        )

    def _read_alert_status(self, motor_id: int, deadline_s: float) -> int | None:
        """Register 70 of one motor, or None when the read budget has no room for it or the read failed."""
        if not self._fits(deadline_s, self._link.single_timeout_s()):
            return None
        try:
            return self._link.read(motor_id, _R["hardware_error_status"])
        except _READ_RETRYABLE as exc:
            log.debug("motor %d: could not read Hardware Error Status: %s", motor_id, exc)
            return None

    # --- recovery helpers -----------------------------------------------------------------------------------

    def _send_wheel_goals(self, goals: Sequence[int]) -> None:
        self._note_bus_silence()
        # The goals first, whatever the watchdogs: every wheel that listens has them at once (a stop above all),
        # and asking a wheel that does not answer (its reply timeouts, its retries) can no longer hold them back.
        self._wheel_writer.write(goals)
        if self._watchdog_may_have_tripped:
            # A tripped wheel refused them (its goals are locked until it is re-armed): once re-armed, again.
            if self._rearm_tripped_watchdogs():
                self._wheel_writer.write(goals)
            self._watchdog_may_have_tripped = False

    def _note_bus_silence(self) -> None:
        """Remember when some wheel has gone unaddressed long enough for its watchdog to have tripped.

        Only packets addressed to a wheel count for it (the per-tick read, the wheel Sync Write, a ping of it):
        whether a motor's watchdog also counts packets for other IDs is UNVERIFIED, so it is not relied on."""
        sent = self._link.last_sent_s
        fed_s = min(sent.get(motor_id, self._created_s) for motor_id in self._wheel_ids)
        silent_s = time.monotonic() - fed_s
        if silent_s > WATCHDOG_SUSPECT_FRACTION * self.settings.bus_watchdog_s:
            self._watchdog_may_have_tripped = True

    def _rearm_tripped_watchdogs(self) -> int:
        """Re-arm every wheel whose Bus Watchdog tripped; how many had. A motor known to be silent is skipped:
        asking it would only keep the bus busy for its reply timeouts, and it is checked once it answers again
        (:meth:`read`)."""
        rearmed = 0
        for motor_id in self._wheel_ids:
            if motor_id in self._silent:
                continue
            if self._read(motor_id, "bus_watchdog") == -1:
                log.warning("motor %d (%s): bus watchdog had tripped; re-arming", motor_id, self._names[motor_id])
                self._write(motor_id, "bus_watchdog", 0)
                self._write(motor_id, "bus_watchdog", self._watchdog_units)
                self.counters.watchdog_rearms += 1
                rearmed += 1
        return rearmed

    def _winch_position(self, motor_id: int) -> int | None:
        """A winch's multi-turn position now, else as the latest sample had it, else None."""
        try:
            return self._read(motor_id, "present_position")
        except (*_LOST, MotorStatusError) as exc:
            log.warning("motor %d: position before reboot unreadable (%s); using the latest sample's", motor_id, exc)
            return self._last_positions.get(motor_id)

    def _restore_turns(self, motor_id: int, before: int | None) -> None:
        """Keep the turns a reboot dropped from a winch's position as its software offset."""
        if before is None:
            log.warning(
                "motor %d (%s): turn count before reboot unknown; its tendon length needs calibrating again",
                motor_id,
                self._names[motor_id],
            )
            return
        after = self._read(motor_id, "present_position")
        lost = turns_lost(before, after)
        self._turn_offsets[motor_id] += lost
        if lost:
            log.info("motor %d (%s): reboot dropped %d turns; kept in software", motor_id, self._names[motor_id], lost)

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
        except PortError as exc:  # the port itself is gone: nothing else will get through it either
            log.warning("could not stop the motors: %s", exc)
        finally:
            self._link.close()

    def _best_effort(self, what: str, action: Callable[[], object]) -> None:
        """Run ``action``; a motor's failure is logged and the caller goes on (a PortError is raised: the rest would
        fail the same way)."""
        try:
            action()
        except MotorError as exc:
            log.warning("could not %s: %s", what, exc)

    def _require_open(self) -> None:
        if not self._open or not self._link.is_open:
            raise PortError(f"{self.settings.port}: motor bus is not open")
