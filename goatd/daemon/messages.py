"""The ``state`` and ``diag`` messages: what each field means, and building them from the tick's figures.

``state`` (``goatd.state/1``, every tick, built by :func:`state_message` from the controller's decisions):
``seq`` (one per tick), ``t`` (Unix s), ``frame_points`` (12 × [x, y, z] m, compliance-centric frame),
``lin_vel`` ([3] m/s), ``ang_vel`` ([3] rad/s), ``gravity`` ([3] unit) — all four null on a tick without an
estimate (``ang_vel`` gyro-corrected) —, ``gyro_correction`` (rad/s about the vertical, what the payload
gyro's slow part added to the network's ``ang_vel``: goatd.daemon.estimate), ``width`` (m, what mixing used)
and ``width_origin`` (estimated / fixed / last_good / fallback),
``cmd`` {"lin" m/s, "yaw" rad/s} (the clamped command in effect; zero after a timeout), ``pid`` {"lin", "yaw"}
(what the controller adds to the command, û − v̂: eq. 3's correction, and on yaw heading hold's too) with
"heading_hold" (true on a tick the heading is held), "heading_error" (rad, the heading estimated since the hold
began, counter-clockwise positive; 0 when not held), "heading_correction" (rad/s, heading hold's part of
pid.yaw) and "cross_track" (m, the offset from the line the hold began on, left positive; 0 when not held),
``wheels`` {"left", "right"} (rim speed goals, m/s) and "limited" (null, speed, accel or speed+accel: which
limit changed eq. 4's mix), ``winches`` {"target", "goal"}
([left, right] m: the morph target and the rate-limited goal), ``faults`` (names: cmd.timeout, imu.stale,
imu.stop, imu.lost, motors.read, motors.timeout, motors.busy, motors.lost, motors.write_gap,
motors.hardware.<role>:<bits>, estimator.nonfinite, estimator.width, estimator.inputs), ``timing`` (the
previous tick's stage times, s, added by the scheduler: a tick's own publishing is timed after its state is sent).

``diag`` (``goatd.diag/1``, 1 Hz, built by :func:`diag_message` from the scheduler's and the controller's
counters): loop period / lateness / per-stage times (p50, p99, max of recent ticks, s), overruns and skipped
deadlines, bus counters, motor health, write gaps and a lost bus (since, why, reopen attempts), IMU rate, link
errors, reopens and how long it has been lost, estimator resets, command counts
(received, rejected, clamped), fault tick counts, sd_notify, and what the caller adds (the scheduling the loop
got, Zenoh's publish errors).

Every field with its unit: README.md, "Telemetry and commands" (a test keeps the two in step). Values stay
Python floats (NaN allowed); the encoder writes non-finite numbers as null.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import numpy.typing as npt

from drivers.interfaces import ImuStats, MotorHealth
from goatd.base.contract import ANGULAR_VELOCITY_SLICE, FRAME_POINT_SLICE, GRAVITY_SLICE, LINEAR_VELOCITY_SLICE
from goatd.control.heading import HeadingTerms
from goatd.control.mixing import WidthReading

if TYPE_CHECKING:  # types only: the controller and the scheduler import this module
    from goatd.daemon.controller import Controller
    from goatd.daemon.scheduler import LoopStats

STATE_SCHEMA: Final = "goatd.state/1"
DIAG_SCHEMA: Final = "goatd.diag/1"


def state_message(
    *,
    seq: int,
    t_unix_s: float,
    outputs: npt.NDArray[np.float64] | None,
    width: WidthReading,
    cmd: tuple[float, float],
    pid: tuple[float, float],
    heading: HeadingTerms,
    sides_m_s: tuple[float, float],
    limited: str | None,
    winch_target_m: tuple[float, float],
    winch_goal_m: tuple[float, ...],
    gyro_correction_rad_s: float,
    faults: Iterable[str],
) -> dict[str, Any]:
    """One tick's ``state``: ``outputs`` the estimator's (None on a tick without an estimate), ``cmd`` and ``pid``
    (forward m/s, yaw rad/s), ``heading`` heading hold's tick, ``sides_m_s`` the (left, right) rim speed goals,
    ``limited`` which limits shaped them."""
    return {
        "schema": STATE_SCHEMA,
        "seq": seq,
        "t": t_unix_s,
        "frame_points": None if outputs is None else outputs[FRAME_POINT_SLICE].reshape(-1, 3).tolist(),
        "lin_vel": None if outputs is None else outputs[LINEAR_VELOCITY_SLICE].tolist(),
        "ang_vel": None if outputs is None else outputs[ANGULAR_VELOCITY_SLICE].tolist(),
        "gravity": None if outputs is None else outputs[GRAVITY_SLICE].tolist(),
        "gyro_correction": gyro_correction_rad_s,
        "width": width.width_m,
        "width_origin": width.origin,
        "cmd": {"lin": cmd[0], "yaw": cmd[1]},
        "pid": {
            "lin": pid[0],
            "yaw": pid[1],
            "heading_hold": heading.engaged,
            "heading_error": heading.error_rad,
            "heading_correction": heading.correction_rad_s,
            "cross_track": heading.cross_track_m,
        },
        "wheels": {"left": sides_m_s[0], "right": sides_m_s[1], "limited": limited},
        "winches": {"target": list(winch_target_m), "goal": list(winch_goal_m)},
        "faults": list(faults),
    }


def diag_message(
    *,
    t_unix_s: float,
    period_s: float,
    stats: LoopStats,
    bus_last_error: str | None,
    bus_counters: Mapping[str, object] | None,
    health: Iterable[MotorHealth],
    imu: ImuStats,
    bus_lost: Mapping[str, Any],
    imu_lost_s: float | None,
    controller: Controller,
    sd_notify: tuple[int, int],
    extra: Mapping[str, Any],
) -> dict[str, Any]:
    """The ``diag`` message: ``stats`` the scheduler's, ``health`` each motor's latest (in ID order),
    ``sd_notify`` (sent, failures), ``extra`` sections the caller adds at the end."""
    s, c = stats, controller
    return {
        "schema": DIAG_SCHEMA,
        "t": t_unix_s,
        "rate_hz": 1.0 / period_s,
        "loop": {
            "ticks": s.ticks,
            "overruns": s.overruns,
            "skipped_deadlines": s.skipped_deadlines,
            "period_s": s.period_s.summary(),
            "lateness_s": s.lateness_s.summary(),
            "tick_s": s.tick_s.summary(),
            "bus_s": s.bus_s.summary(),
            "policy_s": s.policy_s.summary(),
            "control_s": s.control_s.summary(),
            "publish_s": s.publish_s.summary(),
        },
        "bus": {
            "busy_ticks": s.bus_busy,
            "read_timeouts": s.read_timeouts,
            "write_errors": s.write_errors,
            "reboots": s.reboots,
            "reboot_failures": s.reboot_failures,
            "write_gaps": s.write_gaps,
            "read_rides": c.read_rides,
            "lost": dict(bus_lost),
            "last_error": bus_last_error,
            "counters": None if bus_counters is None else dict(bus_counters),
            "health": [
                {
                    "id": h.motor_id,
                    "name": h.name,
                    "temperature_c": h.temperature_c,
                    "input_voltage_v": h.input_voltage_v,
                    "hardware_error": list(h.hardware_error),
                }
                for h in health
            ],
        },
        "imu": {
            "frames": imu.frames,
            "rate_hz": imu.rate_hz,
            "bad_checksums": imu.bad_checksums,
            "resyncs": imu.resyncs,
            "counter_gaps": imu.counter_gaps,
            "reopens": imu.reopens,
            "reads": imu.reads,
            "lost_s": imu_lost_s,
        },
        "estimator": {"resets": c.estimator_resets, "width_rejected": c.estimate.width.rejected},
        "commands": {
            "received": dict(c.commands.received),
            "rejected": dict(c.commands.rejected),
            "clamped": c.commands.clamped,
            "last_rejection": c.commands.last_rejection,
        },
        "faults": dict(c.fault_counts),
        "sd_notify": {"sent": sd_notify[0], "failures": sd_notify[1]},
        **extra,
    }
