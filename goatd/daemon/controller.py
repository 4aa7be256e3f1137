"""The controller: one tick's decisions, from readings to wheel and winch goals, with no I/O and no clock.

The caller (goatd.daemon.scheduler) passes the readings and the times, so tests can run it on made-up
samples. Per tick::

    safety        command timeout, IMU age or loss, motor read failure or loss, motor hardware errors, a gap in
                  the wheel writes  -> faults, stop / hold / resume
    inputs        goatd.daemon.inputs: the sensors record and the 21 inputs from it
    estimate      goatd.daemon.estimate.EstimatePath: the network's step (hidden state held), the gyro correction,
                  W (eq. 5, last good / fallback, or fixed); reset on request, after a gap in the steps, after a bad
                  output or an implausible W
    PID           VelocityPid against the estimated forward speed and yaw rate (eqs. 2-3), the gains of the
                  chosen profile; heading hold (where enabled) shifting the yaw loop's command
    wheels        WheelMixer: eq. 4, rim speed and acceleration limits; or its stop ramp; or zero (held)
    winches       the morph target through a RateLimiter

"Stop" ramps the wheels to zero at the acceleration limit (the robot is fine, its inputs are not); "hold" puts
them at zero at once (the bus or a motor is faulted, so a ramp could not be trusted to arrive). "Ride through" keeps
the last goals on a tick without a reading when the last good one is at most ``control.read_grace_s`` old: in a
100-200 Hz loop one lost reply costs a tick or two, and holding for it would restart the ramp from zero, while
the motors keep their last goals anyway until a write or their Bus Watchdog says otherwise. Stop and hold, and
every estimator reset, clear the PID's memory and the held heading (``VelocityPid.reset``). "Resume" follows a gap in
the wheel writes (a stalled process, a bus lost and reopened, writes skipped behind a stuck read): the motors'
Bus Watchdog may have zeroed the wheels meanwhile, so the ramp restarts from the speeds the motors report and
climbs back under the acceleration limit, never from the goal written before the gap. Commands arrive
between ticks (``on_velocity`` and the others, called on the loop's thread) and take effect on the next one.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.interfaces import ImuSample, MotorSample
from goatd.control import ControlError
from goatd.control.heading import HEADING_OFF, HeadingTerms
from goatd.control.mixing import RateLimiter, WheelMixer, to_sides
from goatd.control.pid import LATE_TICK_PERIODS, VelocityPid
from goatd.control.settings import rim_speed_limit_m_s
from goatd.daemon.commands import CommandRejected, parse, parse_morph, parse_reboot, parse_velocity, short
from goatd.daemon.config import Config
from goatd.daemon.estimate import EstimatePath, Estimator, network_stride
from goatd.daemon.inputs import InputVector, sensors_record
from goatd.daemon.messages import state_message

log = logging.getLogger("goatd.daemon")

ZERO_WHEELS: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
WRITE_GAP_FRACTION = 0.75
"""Wheel goals that have not reached the motors for this fraction of their Bus Watchdog period (``motors.
bus_watchdog_s``) may have been zeroed by it: the ramp restarts from the wheels' measured speeds, not from the last
goal (the same margin as the driver's watchdog check: the motors' clock is not ours)."""
REJECTIONS_LOGGED = 10
"""Rejected commands logged in full per key before the log thins out to one in a thousand."""
WINCH_WRITE_EPS_M = 1e-5
"""A winch goal that moved less than this (0.01 mm, below one encoder pulse on the spool) is not rewritten."""


@dataclass(slots=True)
class CommandCounters:
    """Commands heard since start, by key: what diag reports of them."""

    received: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    clamped: int = 0
    last_rejection: str | None = None


@dataclass(frozen=True, slots=True)
class TickOutput:
    """What one tick decided: the goals for the bus, and the two messages to publish."""

    wheels_m_s: tuple[float, float, float, float]
    """Goals to write now, WHEELS order, m/s (written every tick the bus thread is free: that also feeds the
    motors' Bus Watchdog)."""
    winches_m: tuple[float, float] | None
    """Winch goals to write now, or None when unchanged."""
    state: dict[str, Any]
    sensors: dict[str, Any]
    policy_s: float
    """Time spent in the estimator's step."""


class Controller:
    """Estimator, width, PID, mixing, morphing and the safety rules, tick by tick."""

    def __init__(
        self,
        cfg: Config,
        estimator: Estimator,
        *,
        initial_tendon_m: Sequence[float],
        wheel_names: Mapping[int, str] | None = None,
    ) -> None:
        control = cfg.control
        self.cfg = cfg
        self.control = control
        every_tick = cfg.daemon.estimator_every_tick
        stride = 1 if every_tick else network_stride(control.rate_hz, estimator.metadata)
        self.estimate = EstimatePath(estimator, control, stride=stride)
        self._inputs = InputVector()
        self.pid = VelocityPid.from_settings(control)
        self.mixer = WheelMixer.from_settings(control, rim_speed_limit_m_s(control, cfg.motors.wheels))
        start = (float(initial_tendon_m[0]), float(initial_tendon_m[1]))
        self.winch = RateLimiter(
            start, control.morph_rate_m_s, max_dt_s=LATE_TICK_PERIODS * control.period_s, coupled=False
        )
        self.winch_target_m: tuple[float, float] = start
        self._winch_written_m: tuple[float, float] | None = None
        self.motor_names = dict(wheel_names or {})
        self.commands = CommandCounters()
        self.reboot_requests: list[int] = []
        """Motor IDs whose reboot was commanded and not yet sent to the bus thread."""
        self.cmd_lin_m_s = 0.0
        self.cmd_yaw_rad_s = 0.0
        self.last_cmd_s: float | None = None
        """When the last valid velocity command arrived (monotonic s); None before the first one."""
        self.seq = 0
        self.estimator_resets = 0
        self.fault_counts: Counter[str] = Counter()
        self._reset_requested = False
        self._last_step_s: float | None = None
        self._last_reading_s: float | None = None
        """When the last good motor reading arrived (monotonic s): the read grace counts from it."""
        self.read_rides = 0
        """Ticks without a reading that kept the last goals (``control.read_grace_s``) rather than hold."""
        self._last_decision: tuple[float, float, HeadingTerms] = (0.0, 0.0, HEADING_OFF)
        """The last tick's PID corrections and heading terms: what a tick that rides through still has in force."""
        self._last_outputs: npt.NDArray[np.float64] | None = None

    # --- commands (called on the loop thread) ---------------------------------------------------------------

    def on_velocity(self, payload: bytes, now_s: float) -> None:
        self.commands.received["cmd/vel"] += 1
        try:
            lin, yaw = parse(parse_velocity, payload)
        except CommandRejected as exc:
            self._reject("cmd/vel", exc)
            return
        c = self.control
        clamped_lin = min(c.max_lin_m_s, max(-c.max_lin_m_s, lin))
        clamped_yaw = min(c.max_yaw_rad_s, max(-c.max_yaw_rad_s, yaw))
        if (clamped_lin, clamped_yaw) != (lin, yaw):
            self.commands.clamped += 1
        self.cmd_lin_m_s, self.cmd_yaw_rad_s = clamped_lin, clamped_yaw
        self.last_cmd_s = now_s

    def on_morph(self, payload: bytes) -> None:
        self.commands.received["cmd/morph"] += 1
        try:
            shape, tendon = parse(parse_morph, payload)
            self.winch_target_m = self.control.morph_target_m(shape=shape, tendon_m=tendon)
        except (CommandRejected, ControlError) as exc:
            self._reject("cmd/morph", exc)
            return
        log.info("morph to %s: tendons %.3f, %.3f m", shape or "lengths", *self.winch_target_m)

    def on_reset(self, payload: bytes) -> None:
        del payload  # any message asks for it
        self.commands.received["cmd/reset"] += 1
        self._reset_requested = True

    def on_reboot(self, payload: bytes) -> None:
        """Queue a reboot of one motor (done on the bus thread behind the next write): the way to clear a hardware
        error when ``daemon.reboot_on_hardware_error`` is off, once a person has looked."""
        self.commands.received["cmd/reboot"] += 1
        try:
            motor = parse(parse_reboot, payload)
            ids = {name: motor_id for motor_id, name in self.motor_names.items()}
            motor_id = ids.get(motor) if isinstance(motor, str) else motor
            if motor_id is None or motor_id not in self.motor_names:
                known = ", ".join(f"{name} ({i})" for i, name in sorted(self.motor_names.items()))
                raise CommandRejected(f"no motor {short(motor)} on this robot (known: {known})")
        except CommandRejected as exc:
            self._reject("cmd/reboot", exc)
            return
        if motor_id not in self.reboot_requests:
            self.reboot_requests.append(motor_id)
        log.warning("reboot of %s (motor %d) commanded", self.motor_names[motor_id], motor_id)

    def _reject(self, topic: str, exc: Exception) -> None:
        self.commands.rejected[topic] += 1
        self.commands.last_rejection = f"{topic}: {exc}"
        n = self.commands.rejected[topic]
        # A line each for the first few, then one in a thousand: a fuzzing peer must not fill the journal (diag
        # counts every one).
        if n <= REJECTIONS_LOGGED or n % 1000 == 0:
            suppressed = "; further rejections on this key logged once per 1000" if n == REJECTIONS_LOGGED else ""
            log.warning("rejected %s (%d so far): %s%s", topic, n, exc, suppressed)

    # --- the tick -----------------------------------------------------------------------------------------------

    def step(
        self,
        *,
        now_s: float,
        dt_s: float,
        t_unix_s: float,
        motors: MotorSample | None,
        motor_fault: str | None,
        imu: ImuSample | None,
        imu_age_s: float,
        imu_fault: str | None = None,
        write_gap_s: float = 0.0,
    ) -> TickOutput:
        """One tick. ``motors`` None with ``motor_fault`` naming why (a fault name) when there is no reading;
        ``imu_fault`` a fault of the IMU's link beyond its age (``imu.lost``: the device is gone and being
        reopened); ``write_gap_s`` how long since wheel goals last reached the motors (one period normally)."""
        c = self.control
        faults: list[str] = []
        stop = False  # ramp the wheels to zero
        hold = False  # wheels at zero now (the bus or a motor is faulted)
        resume = False  # restart the wheels' ramp from what the motors report

        if self.last_cmd_s is not None and now_s - self.last_cmd_s > c.command_timeout_s:
            faults.append("cmd.timeout")
            stop = True
            self.cmd_lin_m_s = self.cmd_yaw_rad_s = 0.0
        if imu_fault is not None:
            faults.append(imu_fault)
        if imu_age_s > c.imu_stale_s:
            faults.append("imu.stale")
            if imu_age_s > c.imu_stop_s:
                faults.append("imu.stop")
                stop = True
        ride = False  # no reading, but the last one is recent: the wheels keep their goals
        if motors is None:
            faults.append(motor_fault or "motors.read")
            ride = self._rides_through(motor_fault, now_s)
            hold = not ride
            if ride:
                self.read_rides += 1
        else:
            self._last_reading_s = now_s
            for motor_id, names in motors.hardware_errors:
                faults.append(f"motors.hardware.{self.motor_names.get(motor_id, motor_id)}:{'+'.join(names)}")
                hold = True
            if write_gap_s > WRITE_GAP_FRACTION * self.cfg.motors.bus_watchdog_s:
                # A stall, a lost bus or skipped writes: the motors' Bus Watchdog may have stopped the wheels, or
                # they ran on at the old goal. Only the reading says which; the ramp starts from it.
                faults.append("motors.write_gap")
                resume = True

        # The record published on sensors, and the same readings as the estimator's inputs (goatd.daemon.inputs).
        record = sensors_record(
            seq=self.seq,
            t_unix_s=t_unix_s,
            imu=imu,
            imu_age_s=imu_age_s,
            motors=motors,
            wheel_command_m_s=self.mixer.sides_m_s,
            winch_command_m=self.winch.values,
        )
        x = (
            self._inputs.fill(imu=imu, motors=motors, wheel_command_m_s=self.mixer.sides_m_s)
            if motors is not None
            else None
        )
        if x is not None and bool(np.isfinite(x).all()):
            gap = self._last_step_s is not None and now_s - self._last_step_s > self.cfg.daemon.estimator_gap_s
            if self._reset_requested or gap:
                self._reset_estimator("request" if self._reset_requested else "gap")
            self._last_step_s = now_s
        estimate = self.estimate.step(x)
        outputs, reading, policy_s = estimate.outputs, estimate.width, estimate.policy_s
        if estimate.fault == "estimator.nonfinite":
            faults.append(estimate.fault)
            self._reset_estimator("non-finite output")
        elif estimate.fault == "estimator.width":
            faults.append(estimate.fault)
            self._reset_estimator("implausible width")
        elif estimate.fault == "estimator.inputs" and motors is not None:
            faults.append(estimate.fault)  # an IMU vector missing or a reading non-finite
        est_lin, est_yaw = estimate.lin_m_s, estimate.yaw_rad_s
        if outputs is not None:
            self._last_outputs = outputs

        pid_lin = pid_yaw = 0.0
        heading = HEADING_OFF
        if hold:
            self.pid.reset()
            self.mixer.reset(0.0, 0.0)
            wheels = ZERO_WHEELS
            limited: str | None = None
        else:
            if resume:
                assert motors is not None
                self.pid.reset()
                self.mixer.reset(*to_sides([w.velocity_m_s for w in motors.wheels]))
                dt_s = min(dt_s, c.period_s)  # one period's step from the reading, not a stall's worth
            if stop:
                self.pid.reset()
                command = self.mixer.ramp_to_zero(dt_s)
            elif ride:
                pid_lin, pid_yaw, heading = self._last_decision
                command = self.mixer.hold_last()
            else:
                correction = self.pid.update(
                    self.cmd_lin_m_s, self.cmd_yaw_rad_s, est_lin, est_yaw, dt_s, est_side_m_s=estimate.side_m_s
                )
                pid_lin, pid_yaw = correction.lin.correction, correction.yaw_correction_rad_s
                heading = correction.heading
                command = self.mixer.step(correction.lin.output, correction.yaw.output, reading.width_m, dt_s)
            wheels = command.wheels_m_s
            limits = [name for name, on in (("speed", command.saturated), ("accel", command.accel_limited)) if on]
            limited = "+".join(limits) or None
        self._last_decision = (pid_lin, pid_yaw, heading)

        winches: tuple[float, float] | None = None
        if motors is not None:
            left_m, right_m = self.winch.update(self.winch_target_m, dt_s)
            moved = (
                self._winch_written_m is None
                or max(abs(a - b) for a, b in zip((left_m, right_m), self._winch_written_m, strict=True))
                > WINCH_WRITE_EPS_M
            )
            if moved:
                winches = (left_m, right_m)
                self._winch_written_m = winches

        for name in faults:
            self.fault_counts[name.split(":")[0]] += 1
        record["faults"] = list(faults)
        sides = self.mixer.sides_m_s if not hold else (0.0, 0.0)
        state = state_message(
            seq=self.seq,
            t_unix_s=t_unix_s,
            outputs=outputs,
            width=reading,
            cmd=(self.cmd_lin_m_s, self.cmd_yaw_rad_s),
            pid=(pid_lin, pid_yaw),
            heading=heading,
            sides_m_s=sides,
            limited=limited,
            winch_target_m=self.winch_target_m,
            winch_goal_m=self.winch.values,
            gyro_correction_rad_s=self.estimate.gyro.value_rad_s,
            faults=faults,
        )
        self.seq += 1
        return TickOutput(wheels, winches, state, record, policy_s)

    def _rides_through(self, motor_fault: str | None, now_s: float) -> bool:
        """A tick without a reading keeps the last goals: a read that failed, timed out or found the bus busy (not a
        bus that is gone) within ``control.read_grace_s`` of the last good reading."""
        if motor_fault == "motors.lost" or self._last_reading_s is None:
            return False
        return now_s - self._last_reading_s <= self.control.read_grace_s

    def winch_write_failed(self) -> None:
        """The last winch goal may not have reached the motors: write it again next tick."""
        self._winch_written_m = None

    def _reset_estimator(self, why: str) -> None:
        self.estimate.reset()
        self.estimator_resets += 1
        self._reset_requested = False
        self.pid.reset()  # its memory came from the old hidden state's estimates
        log.info("estimator hidden state reset (%s)", why)
