"""The paper's feedforward velocity PID with wind-down (Yuryev et al., §II-D, eqs. 2-3), one loop per axis.

The paper, at its 20 Hz control step k::

    e_k = v̂_k − v_k                                                               (eq. 2)
    û_k = v̂_k + K_p e_k + K_i Σ_{i=0..k} e_i α^(k−i) + K_d (e_k − e_{k−1})         (eq. 3)

with v̂ the commanded and v the measured (estimated) velocity. The wind-down α < 1 weights an error i steps old
by α^i: the integral is a leaky sum that forgets old errors geometrically *every step*, whatever the command
does, so it cannot saturate (it is bounded by max|e| / (1 − α)). Recursively, S_k = α S_{k−1} + e_k.

What is implemented, with n = dt / T_ref (T_ref = 1 / pid_reference_rate_hz, the rate the gains are tuned at)::

    S_k = α^n S_{k−1} + e_k (1 − α^n) / (1 − α)         (n for α = 1), then clamped: |K_i S_k| ≤ integral_limit
    D_k = −(v_k − v_{k−1}) / n,   low-passed with time constant derivative_filter_s (0: not filtered)
    û_k = v̂_k + K_p e_k + K_i S_k + K_d D_k

At n = 1 (the loop at the reference rate, on time) the sum is eq. 3's exactly. For other n it is the exact
discretisation of the same leaky integrator, so 100 Hz, or a late tick, gives the same behaviour in time (the
same forgetting time constant −T_ref / ln α, the same steady state e / (1 − α)) with the paper's gains unchanged.

The derivative is taken on the measurement, not on the error: it equals eq. 3's K_d (e_k − e_{k−1}) except when the
command changes, where eq. 3 adds a one-tick kick K_d Δv̂. The feed-forward term already passes a command step
straight through, so the kick only adds a spike that the acceleration limiter would eat; on the measurement the
derivative damps the robot's own motion and nothing else. Its optional low-pass is for higher loop rates, where
the one-step difference of the estimator's output is noisier.

The sum also starts afresh where eq. 3 does not say so: when both commands are zero (``zero_command_idle``), and
for one loop when its command changes sign or goes to or from zero (``integral_reset_on_sign_change``). With the
paper profile's 20 s memory a sum built for a turn would turn the robot on for seconds after the turn ended.

A tick later than ``max_dt_s`` (the loop stalled) integrates at most ``max_dt_s`` and takes no derivative: a
difference across the gap says nothing about the present. ``dt_s`` comes from the caller's absolute-deadline
loop (the time since the previous update), never from a clock read here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from goatd.base.contract import ANGULAR_VELOCITY_SLICE, LINEAR_VELOCITY_SLICE, N_OUTPUTS
from goatd.control import ZERO_COMMAND, ControlError
from goatd.control.gains import PidGainsSettings
from goatd.control.heading import HEADING_OFF, HeadingHold, HeadingTerms
from goatd.control.settings import ControlSettings

LATE_TICK_PERIODS = 5.0
"""A tick more than this many control periods after the previous one is late: see the module docstring."""


@dataclass(frozen=True, slots=True)
class PidTerms:
    """One loop's output and its parts (for telemetry), in the loop's unit (m/s or rad/s)."""

    output: float
    """û: what goes to wheel mixing."""
    feedforward: float
    """v̂, the command."""
    proportional: float
    integral: float
    derivative: float

    @property
    def correction(self) -> float:
        """What the PID adds to the feed-forward (û − v̂): the state topic's "pid" values."""
        return self.output - self.feedforward


class PidLoop:
    """One feedforward PID loop with wind-down (eq. 3), for one axis."""

    def __init__(
        self,
        gains: PidGainsSettings,
        *,
        wind_down: float,
        reference_period_s: float,
        max_dt_s: float,
        derivative_filter_s: float = 0.0,
    ) -> None:
        if not 0.0 <= wind_down <= 1.0:
            raise ControlError(f"wind-down α must be in [0, 1], found {wind_down}")
        if not (reference_period_s > 0.0 and max_dt_s > 0.0 and derivative_filter_s >= 0.0):
            raise ControlError("reference_period_s and max_dt_s must be > 0 s, derivative_filter_s >= 0 s")
        self.gains = gains
        self.wind_down = wind_down
        self.reference_period_s = reference_period_s
        self.max_dt_s = max_dt_s
        self.derivative_filter_s = derivative_filter_s
        self.late_ticks = 0
        """Updates whose dt exceeded max_dt_s."""
        self.invalid_measurements = 0
        """Updates whose measurement was not finite (feed-forward and the decayed integral only)."""
        self._sum = 0.0  # S_k, in error units x reference steps
        self._last_measured: float | None = None
        self._derivative = 0.0  # filtered D_k, per reference step

    @property
    def integral_sum(self) -> float:
        """S_k, the wind-down sum of past errors (error units x reference steps)."""
        return self._sum

    def reset(self) -> None:
        """Forget the integral and the derivative's memory (after a fault, a mode change, an estimator reset)."""
        self._sum = 0.0
        self._last_measured = None
        self._derivative = 0.0

    def clear_integral(self) -> None:
        """Forget the sum alone (the derivative keeps its memory): a command the sum was not built for."""
        self._sum = 0.0

    def update(self, command: float, measured: float, dt_s: float) -> PidTerms:
        """One control step: command v̂ and measurement v in the loop's unit, dt_s since the previous update."""
        if not math.isfinite(command):
            raise ControlError(f"command must be finite, found {command!r}")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ControlError(f"dt must be a positive number of seconds, found {dt_s!r}")
        late = dt_s > self.max_dt_s
        if late:
            self.late_ticks += 1
            dt_s = self.max_dt_s
        n = dt_s / self.reference_period_s
        decay = self.wind_down**n
        if not math.isfinite(measured):
            # No error to act on: keep the command and what the integral already knew, still winding down.
            self.invalid_measurements += 1
            self._sum = self._clamp(self._sum * decay)
            self._last_measured = None
            self._derivative = 0.0
            integral = self.gains.ki * self._sum
            return PidTerms(command + integral, command, 0.0, integral, 0.0)

        error = command - measured  # eq. 2
        weight = n if self.wind_down == 1.0 else (1.0 - decay) / (1.0 - self.wind_down)
        self._sum = self._clamp(self._sum * decay + error * weight)

        if self._last_measured is None or late:
            self._derivative = 0.0  # nothing recent to difference against: no kick on the first tick
        else:
            raw = -(measured - self._last_measured) / n  # per reference step, as eq. 3's difference
            beta = dt_s / (self.derivative_filter_s + dt_s)  # 1 without a filter
            self._derivative += beta * (raw - self._derivative)
        self._last_measured = measured

        proportional = self.gains.kp * error
        integral = self.gains.ki * self._sum
        derivative = self.gains.kd * self._derivative
        return PidTerms(command + proportional + integral + derivative, command, proportional, integral, derivative)

    def _clamp(self, value: float) -> float:
        # Anti-windup: the sum is clamped so that K_i S never exceeds the limit. With K_i = 0 there is no term
        # and the sum is kept at zero, so nothing stale appears if the loop is rebuilt with another gain.
        if self.gains.ki == 0.0:
            return 0.0
        bound = self.gains.integral_limit / self.gains.ki
        return min(bound, max(-bound, value))


@dataclass(frozen=True, slots=True)
class VelocityCorrection:
    """Both loops' results for one tick."""

    lin: PidTerms
    """Forward velocity, m/s."""
    yaw: PidTerms
    """Yaw rate, rad/s."""
    mode: str
    """"pid" (eq. 3), "feedforward" (PID off: û = v̂) or "idle" (both commands zero with zero_command_idle)."""
    heading: HeadingTerms = HEADING_OFF
    """Heading hold's part: its correction is in the yaw loop's feed-forward (yaw.feedforward = v̂_φ + c)."""

    @property
    def yaw_correction_rad_s(self) -> float:
        """What the controller adds to the yaw command, û_φ − v̂_φ: eq. 3's correction plus heading hold's (the
        state topic's "pid" yaw value)."""
        return self.yaw.correction + self.heading.correction_rad_s


class VelocityPid:
    """The forward-velocity and yaw-rate loops together, with the PID-off and zero-command modes, and heading
    hold (goatd.control.heading) shifting the yaw loop's command where it is enabled."""

    def __init__(
        self,
        forward: PidLoop,
        yaw: PidLoop,
        *,
        enabled: bool = True,
        zero_command_idle: bool = True,
        integral_reset_on_sign_change: bool = True,
        heading: HeadingHold | None = None,
    ) -> None:
        self.forward = forward
        self.yaw = yaw
        self.enabled = enabled
        self.zero_command_idle = zero_command_idle
        self.integral_reset_on_sign_change = integral_reset_on_sign_change
        self.heading = heading
        """None: no heading hold (the paper's controller)."""
        self._signs: tuple[int, int] | None = None
        """The previous tick's command signs (forward, yaw; 0 for a zero command); None after a reset."""

    @classmethod
    def from_settings(cls, settings: ControlSettings) -> VelocityPid:
        """Both loops from the ``control:`` section, with the gains in force (``settings.gains``: the chosen
        profile's and any override), and heading hold where enabled (max_dt_s = LATE_TICK_PERIODS periods)."""
        max_dt_s = LATE_TICK_PERIODS * settings.period_s
        gains = settings.gains

        def loop(loop_gains: PidGainsSettings) -> PidLoop:
            return PidLoop(
                loop_gains,
                wind_down=gains.wind_down,
                reference_period_s=1.0 / settings.pid_reference_rate_hz,
                max_dt_s=max_dt_s,
                derivative_filter_s=settings.derivative_filter_s,
            )

        return cls(
            loop(gains.forward),
            loop(gains.yaw),
            enabled=settings.pid_enabled,
            zero_command_idle=settings.zero_command_idle,
            integral_reset_on_sign_change=settings.integral_reset_on_sign_change,
            heading=HeadingHold.from_settings(settings, max_dt_s=max_dt_s) if settings.heading_hold else None,
        )

    def reset(self) -> None:
        """Forget both loops' memory and the held heading."""
        self.forward.reset()
        self.yaw.reset()
        self._signs = None
        if self.heading is not None:
            self.heading.reset()

    def update(
        self,
        cmd_lin_m_s: float,
        cmd_yaw_rad_s: float,
        est_lin_m_s: float,
        est_yaw_rad_s: float,
        dt_s: float,
        *,
        est_side_m_s: float = 0.0,
    ) -> VelocityCorrection:
        """One tick: commanded and estimated forward velocity and yaw rate; dt_s since the previous tick; the
        estimated side speed (m/s, left positive) for heading hold's line term."""
        if not (math.isfinite(cmd_lin_m_s) and math.isfinite(cmd_yaw_rad_s)):
            raise ControlError(f"commands must be finite, found lin {cmd_lin_m_s!r}, yaw {cmd_yaw_rad_s!r}")
        if not self.enabled:
            self.reset()
            return VelocityCorrection(_passthrough(cmd_lin_m_s), _passthrough(cmd_yaw_rad_s), "feedforward")
        if self.zero_command_idle and abs(cmd_lin_m_s) <= ZERO_COMMAND and abs(cmd_yaw_rad_s) <= ZERO_COMMAND:
            # Standing still is not a tracking task: eq. 3 at v̂ = 0 would turn the estimator's noise and bias at
            # rest into wheel motion. The loops restart clean when a command arrives.
            self.reset()
            return VelocityCorrection(_passthrough(0.0), _passthrough(0.0), "idle")
        signs = (_sign(cmd_lin_m_s), _sign(cmd_yaw_rad_s))
        if self.integral_reset_on_sign_change and self._signs is not None:
            # What a sum learned tracking one command is wrong for the other: built to make up the slip of a turn,
            # it would keep a robot told to stop turning turning for as long as its memory (33° over 15 s after a
            # 0.5 rad/s turn at the paper profile's α, measured). Sign, not size: a weak wheel's drift is learned
            # at a zero yaw command and kept while it stays zero, heading hold's correction included.
            for loop, before, now in zip((self.forward, self.yaw), self._signs, signs, strict=True):
                if now != before:
                    loop.clear_integral()
        self._signs = signs
        heading = HEADING_OFF
        if self.heading is not None:
            heading = self.heading.update(
                cmd_lin_m_s, cmd_yaw_rad_s, est_yaw_rad_s, dt_s, est_lin_m_s=est_lin_m_s, est_side_m_s=est_side_m_s
            )
        return VelocityCorrection(
            self.forward.update(cmd_lin_m_s, est_lin_m_s, dt_s),
            self.yaw.update(cmd_yaw_rad_s + heading.correction_rad_s, est_yaw_rad_s, dt_s),
            "pid",
            heading,
        )


def _sign(command: float) -> int:
    """+1, -1, or 0 for a command within ZERO_COMMAND of zero."""
    return 0 if abs(command) <= ZERO_COMMAND else (1 if command > 0.0 else -1)


def _passthrough(command: float) -> PidTerms:
    return PidTerms(command, command, 0.0, 0.0, 0.0)


def estimated_velocities(outputs: ArrayLike) -> tuple[float, float]:
    """(forward m/s, yaw rad/s) from the estimator's 45 de-normalised outputs: the compliance-centric frame's
    linear velocity x and angular velocity z (goatd.base.contract). Non-finite values pass through (PidLoop
    handles them)."""
    values = np.asarray(outputs, dtype=np.float64).reshape(-1)
    if values.shape[0] != N_OUTPUTS:
        raise ControlError(f"expected the estimator's {N_OUTPUTS} outputs, found {values.shape[0]}")
    return float(values[LINEAR_VELOCITY_SLICE][0]), float(values[ANGULAR_VELOCITY_SLICE][2])
