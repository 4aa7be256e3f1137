"""Width W (paper eq. 5), wheel mixing (eq. 4), and the limits between the PID and the wheels.

Per tick, in this order::

    clamp_command(cmd)             velocity command to ±max_lin_m_s, ±max_yaw_rad_s
    VelocityPid.update(...)        û_x, û_φ (goatd.control.pid)
    WidthSource.update(outputs)    W: estimated (eq. 5) with fallbacks, or fixed
    WheelMixer.step(û_x, û_φ, W)   eq. 4, then the rim speed limit, then the acceleration limit
                                   -> four rim speeds in WHEELS order, m/s, forward positive

The wheel speeds are rim ground speeds in m/s, forward positive, as drivers.interfaces defines them; the driver
applies each motor's direction sign and the wheel radius.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from goatd.base.contract import FRAME_POINT_SLICE, N_OUTPUTS, WIDTH_LEFT_POINTS, WIDTH_RIGHT_POINTS
from goatd.base.layout import WHEELS
from goatd.control import ControlError
from goatd.control.pid import LATE_TICK_PERIODS
from goatd.control.settings import ControlSettings

WHEEL_SIDES: tuple[Literal["left", "right"], ...] = tuple("left" if w.endswith("_left") else "right" for w in WHEELS)
"""Which side each entry of WHEELS is on: fl, rl left; rr, fr right."""

assert WHEEL_SIDES == ("left", "left", "right", "right")

# --- width W (eq. 5) ----------------------------------------------------------------------------------------


def estimated_width_m(
    outputs: ArrayLike,
    left_points: Sequence[int] = WIDTH_LEFT_POINTS,
    right_points: Sequence[int] = WIDTH_RIGHT_POINTS,
) -> float:
    """W = ‖mean(p_left) − mean(p_right)‖₂ (eq. 5) from the estimator's 45 outputs.

    ``left_points``/``right_points`` index the 12 frame points (the artefact's metadata names them; the defaults
    are goatd.base.contract'). NaN if any point used is not finite."""
    values = np.asarray(outputs, dtype=np.float64).reshape(-1)
    if values.shape[0] != N_OUTPUTS:
        raise ControlError(f"expected the estimator's {N_OUTPUTS} outputs, found {values.shape[0]}")
    points = values[FRAME_POINT_SLICE].reshape(-1, 3)
    if not left_points or not right_points:
        raise ControlError("eq. 5 needs at least one point on each side")
    left = points[list(left_points)].mean(axis=0)
    right = points[list(right_points)].mean(axis=0)
    return float(np.linalg.norm(left - right))


WidthOrigin = Literal["estimated", "fixed", "last_good", "fallback"]


@dataclass(frozen=True, slots=True)
class WidthReading:
    width_m: float
    origin: WidthOrigin
    """estimated (this tick's eq. 5), fixed (config), last_good (estimate rejected, previous good one kept) or
    fallback (estimate rejected and none good yet)."""

    @property
    def rejected(self) -> bool:
        """This tick's estimate was non-finite or implausible: the daemon flags it (and resets the estimator)."""
        return self.origin in ("last_good", "fallback")


class WidthSource:
    """The W that mixing uses: eq. 5 on each tick's estimate, or the configured fixed width (the paper's
    comparison), with the fallback rules for a bad estimate."""

    def __init__(
        self,
        *,
        mode: Literal["estimated", "fixed"] | str,
        fixed_width_m: float,
        fallback_width_m: float,
        min_width_m: float,
        max_width_m: float,
        left_points: Sequence[int] = WIDTH_LEFT_POINTS,
        right_points: Sequence[int] = WIDTH_RIGHT_POINTS,
    ) -> None:
        if mode not in ("estimated", "fixed"):
            raise ControlError(f"width mode must be estimated or fixed, found {mode!r}")
        self.mode = mode
        self.fixed_width_m = fixed_width_m
        self.fallback_width_m = fallback_width_m
        self.min_width_m = min_width_m
        self.max_width_m = max_width_m
        self.left_points = tuple(left_points)
        self.right_points = tuple(right_points)
        self.rejected = 0
        """Estimates refused (non-finite or outside [min_width_m, max_width_m])."""
        self._last_good_m: float | None = None

    @classmethod
    def from_settings(
        cls,
        settings: ControlSettings,
        left_points: Sequence[int] = WIDTH_LEFT_POINTS,
        right_points: Sequence[int] = WIDTH_RIGHT_POINTS,
    ) -> WidthSource:
        return cls(
            mode=settings.width_mode,
            fixed_width_m=settings.fixed_width_m,
            fallback_width_m=settings.fallback_width_m,
            min_width_m=settings.min_width_m,
            max_width_m=settings.max_width_m,
            left_points=left_points,
            right_points=right_points,
        )

    @property
    def last_good_m(self) -> float | None:
        return self._last_good_m

    def update(self, outputs: ArrayLike | None) -> WidthReading:
        """This tick's W from the estimator's outputs (None: no estimate this tick, e.g. the policy failed)."""
        if self.mode == "fixed":
            return WidthReading(self.fixed_width_m, "fixed")
        width_m = math.nan if outputs is None else estimated_width_m(outputs, self.left_points, self.right_points)
        if math.isfinite(width_m) and self.min_width_m <= width_m <= self.max_width_m:
            self._last_good_m = width_m
            return WidthReading(width_m, "estimated")
        self.rejected += 1
        if self._last_good_m is not None:
            return WidthReading(self._last_good_m, "last_good")
        return WidthReading(self.fallback_width_m, "fallback")


# --- mixing (eq. 4) and limits ------------------------------------------------------------------------------


def mix(u_lin_m_s: float, u_yaw_rad_s: float, width_m: float) -> tuple[float, float]:
    """Eq. 4: (v_left, v_right) = (û_x − û_φ W/2, û_x + û_φ W/2). Positive yaw (counter-clockwise seen from
    above, Z up) makes the right side faster."""
    half = 0.5 * width_m * u_yaw_rad_s
    return u_lin_m_s - half, u_lin_m_s + half


def unmix(left_m_s: float, right_m_s: float, width_m: float) -> tuple[float, float]:
    """The inverse of :func:`mix`: (forward m/s, yaw rad/s) that side speeds give at width W."""
    if not width_m > 0.0:
        raise ControlError(f"width must be > 0 m, found {width_m!r}")
    return 0.5 * (left_m_s + right_m_s), (right_m_s - left_m_s) / width_m


def to_wheels(left_m_s: float, right_m_s: float) -> tuple[float, float, float, float]:
    """Side speeds to the four rim speeds in WHEELS order (fl, rl left; rr, fr right)."""
    fl, rl, rr, fr = (left_m_s if side == "left" else right_m_s for side in WHEEL_SIDES)
    return fl, rl, rr, fr


def to_sides(wheels_m_s: Sequence[float]) -> tuple[float, float]:
    """The inverse of :func:`to_wheels` for measured rim speeds (WHEELS order): each side's wheels averaged;
    a side whose mean is not finite reads 0."""
    means = []
    for name in ("left", "right"):
        speeds = [v for v, side in zip(wheels_m_s, WHEEL_SIDES, strict=True) if side == name]
        mean = sum(speeds) / len(speeds)
        means.append(mean if math.isfinite(mean) else 0.0)
    return means[0], means[1]


@dataclass(frozen=True, slots=True)
class ClampedCommand:
    lin_m_s: float
    yaw_rad_s: float
    clamped: bool
    """Either component was beyond its limit."""


def clamp_command(lin_m_s: float, yaw_rad_s: float, max_lin_m_s: float, max_yaw_rad_s: float) -> ClampedCommand:
    """A velocity command clamped to the configured maxima, each component on its own. Non-finite values are
    malformed commands, refused upstream; here they raise ControlError."""
    if not (math.isfinite(lin_m_s) and math.isfinite(yaw_rad_s)):
        raise ControlError(f"velocity command must be finite, found lin {lin_m_s!r}, yaw {yaw_rad_s!r}")
    lin = min(max_lin_m_s, max(-max_lin_m_s, lin_m_s))
    yaw = min(max_yaw_rad_s, max(-max_yaw_rad_s, yaw_rad_s))
    return ClampedCommand(lin, yaw, lin != lin_m_s or yaw != yaw_rad_s)


def limit_speed(left_m_s: float, right_m_s: float, limit_m_s: float) -> tuple[float, float, bool]:
    """Both side speeds scaled by one factor so that neither exceeds ±limit: the ratio of the two, hence the path's
    curvature, is kept (clipping each side alone would turn a fast curve into a straighter one). Returns
    (left, right, saturated)."""
    peak = max(abs(left_m_s), abs(right_m_s))
    if peak <= limit_m_s:
        return left_m_s, right_m_s, False
    scale = limit_m_s / peak
    # min/max: scaling can round a hair past the limit; the limit is a promise.
    return (
        min(limit_m_s, max(-limit_m_s, left_m_s * scale)),
        min(limit_m_s, max(-limit_m_s, right_m_s * scale)),
        True,
    )


def step_toward(current: float, target: float, max_delta: float) -> float:
    """``current`` moved towards ``target`` by at most ``max_delta`` (>= 0)."""
    if target > current:
        return min(target, current + max_delta)
    return max(target, current - max_delta)


class RateLimiter:
    """Values that move towards their targets at most ``rate × dt`` per update.

    ``coupled``: all channels' steps are scaled by one factor (the largest step fits the rate), so a vector keeps
    its direction while it ramps (the wheels: left and right together, keeping the curvature); otherwise each
    channel is limited alone (the winches: each tendon at the morph rate). dt is capped at ``max_dt_s`` so that
    a late tick after a stall cannot jump."""

    def __init__(self, initial: Sequence[float], rate_per_s: float, *, max_dt_s: float, coupled: bool) -> None:
        if not (rate_per_s > 0.0 and max_dt_s > 0.0):
            raise ControlError("rate and max_dt_s must be > 0")
        self.rate_per_s = rate_per_s
        self.max_dt_s = max_dt_s
        self.coupled = coupled
        self._values = tuple(float(v) for v in initial)
        self.limited = False
        """The last update could not reach its target."""

    @property
    def values(self) -> tuple[float, ...]:
        return self._values

    def reset(self, values: Sequence[float]) -> None:
        """Start from ``values`` (what the actuators are known to be doing), no ramp."""
        if len(values) != len(self._values):
            raise ControlError(f"expected {len(self._values)} values, found {len(values)}")
        self._values = tuple(float(v) for v in values)

    def update(self, targets: Sequence[float], dt_s: float) -> tuple[float, ...]:
        if len(targets) != len(self._values):
            raise ControlError(f"expected {len(self._values)} targets, found {len(targets)}")
        if not all(math.isfinite(t) for t in targets):
            raise ControlError(f"targets must be finite, found {list(targets)}")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ControlError(f"dt must be a positive number of seconds, found {dt_s!r}")
        max_delta = self.rate_per_s * min(dt_s, self.max_dt_s)
        deltas = [t - v for t, v in zip(targets, self._values, strict=True)]
        if self.coupled:
            peak = max((abs(d) for d in deltas), default=0.0)
            scale = 1.0 if peak <= max_delta else max_delta / peak
            self.limited = scale < 1.0
            moved = [v + d * scale for v, d in zip(self._values, deltas, strict=True)] if scale < 1.0 else list(targets)
        else:
            self.limited = any(abs(d) > max_delta for d in deltas)
            moved = [step_toward(v, t, max_delta) for t, v in zip(targets, self._values, strict=True)]
        self._values = tuple(moved)
        return self._values


@dataclass(frozen=True, slots=True)
class WheelCommand:
    """What to write to the wheels this tick, and why it differs from eq. 4's raw mix."""

    left_m_s: float
    right_m_s: float
    wheels_m_s: tuple[float, float, float, float]
    """Rim speeds in WHEELS order, forward positive: the argument of MotorBus.write_wheels."""
    saturated: bool
    """The rim speed limit scaled the mix down."""
    accel_limited: bool
    """The acceleration limit held the wheels back from the (speed-limited) mix."""


class WheelMixer:
    """Eq. 4, the rim speed limit and the acceleration limit, with the wheels' last command as its state."""

    def __init__(self, *, speed_limit_m_s: float, accel_limit_m_s2: float, max_dt_s: float) -> None:
        if not speed_limit_m_s > 0.0:
            raise ControlError(f"speed limit must be > 0 m/s, found {speed_limit_m_s!r}")
        self.speed_limit_m_s = speed_limit_m_s
        self._ramp = RateLimiter((0.0, 0.0), accel_limit_m_s2, max_dt_s=max_dt_s, coupled=True)

    @classmethod
    def from_settings(cls, settings: ControlSettings, speed_limit_m_s: float) -> WheelMixer:
        """``speed_limit_m_s``: goatd.control.settings.rim_speed_limit_m_s(control, motors.wheels)."""
        return cls(
            speed_limit_m_s=speed_limit_m_s,
            accel_limit_m_s2=settings.max_accel_m_s2,
            max_dt_s=LATE_TICK_PERIODS * settings.period_s,
        )

    @property
    def sides_m_s(self) -> tuple[float, float]:
        """The last (left, right) command."""
        left, right = self._ramp.values
        return left, right

    def reset(self, left_m_s: float = 0.0, right_m_s: float = 0.0) -> None:
        """Start from known side speeds (after the driver held the wheels at zero, say), within the limit."""
        left, right, _ = limit_speed(left_m_s, right_m_s, self.speed_limit_m_s)
        self._ramp.reset((left, right))

    def step(self, u_lin_m_s: float, u_yaw_rad_s: float, width_m: float, dt_s: float) -> WheelCommand:
        """One tick: the PID's û_x (m/s) and û_φ (rad/s), this tick's W (m), dt_s since the previous tick."""
        if not (math.isfinite(u_lin_m_s) and math.isfinite(u_yaw_rad_s)):
            raise ControlError(f"PID output must be finite, found {u_lin_m_s!r}, {u_yaw_rad_s!r}")
        if not (math.isfinite(width_m) and width_m > 0.0):
            raise ControlError(f"width must be a positive number of metres, found {width_m!r}")
        left, right, saturated = limit_speed(*mix(u_lin_m_s, u_yaw_rad_s, width_m), self.speed_limit_m_s)
        return self._command(left, right, dt_s, saturated)

    def hold_last(self) -> WheelCommand:
        """The last command again, unchanged (a tick without a reading that rides through on the last goals)."""
        left, right = self._ramp.values
        return WheelCommand(left, right, to_wheels(left, right), False, False)

    def ramp_to_zero(self, dt_s: float) -> WheelCommand:
        """One tick of stopping (command timeout, stale IMU, shutdown): the wheels decelerate at the acceleration
        limit, together, until they stand. Bypasses the PID: a stopping robot should not be steered by it."""
        return self._command(0.0, 0.0, dt_s, False)

    def _command(self, left: float, right: float, dt_s: float, saturated: bool) -> WheelCommand:
        new_left, new_right = self._ramp.update((left, right), dt_s)
        return WheelCommand(new_left, new_right, to_wheels(new_left, new_right), saturated, self._ramp.limited)
