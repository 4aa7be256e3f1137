"""Heading hold: driving with a zero yaw command, the yaw loop closes on the heading as well as on the rate.

The paper's yaw loop (eq. 3) tracks a yaw *rate*. A steady drift (a weak wheel, a side slope) leaves a residual
rate that its leaky integral forgets rather than removes, and the heading it has already turned away is never won
back. Heading hold is an outer loop for the one command that means "keep this heading": a forward command that is
not zero with a yaw command below ``heading_yaw_threshold_rad_s``. Per tick, with ω̂ the estimated yaw rate (the
compliance-centric frame's angular velocity z: counter-clockwise seen from above, a left turn, is positive) and
dt the time since the previous tick::

    e_k = clamp(e_{k-1} + ω̂_k dt, ±heading_max_error_rad)        heading error: left of the held heading > 0
    y_k = clamp(y_{k-1} + (û_k sin e_k + v̂_k cos e_k) dt, ±heading_max_cross_track_m)   offset: left of the line > 0
    c_k = clamp(−k_h (e_k + k_y y_k), ±heading_max_correction_rad_s)   the yaw-rate correction
    v̂_φ + c_k                                                     what the yaw loop (eq. 3) is asked to track

with k_h = heading_gain_per_s, k_y = heading_line_gain_rad_m, û and v̂ the estimated forward and side speeds (the
frame's x and y, left positive). The y term holds the line the hold began on, not only its heading: a weak wheel
turns the robot before the yaw loop can answer, and the heading won back afterwards leaves the offset built up
meanwhile (measured: 0.65 m within 8 s with the front-right wheel at 75 %); a weak front wheel also makes the
rover crab, its heading held while it slides sideways (the v̂ term). With the yaw loop fast against the heading
loop, ÿ + k_h ẏ + k_h û k_y y = 0: damping ζ = √(k_h / (4 û k_y)), 0.8 at 0.4 m/s with k_h 1/s and k_y 1 rad/m,
more at lower speeds; k_y 0 is heading alone.

A robot drifting left (ω̂ > 0) builds a positive error and is steered right (c < 0). At steady state the
estimated yaw rate is zero and the error is what it takes to keep it there (a sub-threshold yaw command included:
it becomes a small fixed heading offset, not a turn). The held heading is taken afresh (e = 0, no correction) on
the first tick the conditions hold and dropped whenever they do not: a yaw command at or above the threshold, a
zero forward command (both commands zero included), a non-finite estimate. The daemon's controller also drops it
with the PID's memory on a command timeout, on every fault that stops or holds the wheels and on an estimator
reset. A tick later than ``max_dt_s`` integrates at most ``max_dt_s``, as the PID's integral does.

The heading and the offset are dead reckoning on the estimate: they hold what the estimator sees. A bias b in the
yaw estimate is held as a true turn at −b (the daemon's gyro correction keeps b to the gyro's own bias,
goatd.daemon.estimate), an error in the speeds moves the offset; a side slip counts as far as the estimator
reads it, and no onboard sensor measures a steady one directly. A global
reference (SLAM, GNSS, a compass) is what would remove them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from goatd.control import ZERO_COMMAND, ControlError
from goatd.control.settings import ControlSettings


@dataclass(frozen=True, slots=True)
class HeadingTerms:
    """One tick of heading hold (for the yaw loop and for telemetry)."""

    engaged: bool
    """Whether the heading is held this tick."""
    error_rad: float
    """e: the heading estimated since the hold began, counter-clockwise positive; 0 when not engaged."""
    correction_rad_s: float
    """c: what is added to the yaw command; 0 when not engaged."""
    cross_track_m: float = 0.0
    """y: the offset from the line the hold began on, left positive; 0 when not engaged."""


HEADING_OFF = HeadingTerms(False, 0.0, 0.0)
"""Heading hold not engaged this tick."""


class HeadingHold:
    """The bounded heading integrator and its proportional yaw-rate correction (see the module docstring)."""

    def __init__(
        self,
        *,
        gain_per_s: float,
        max_error_rad: float,
        max_correction_rad_s: float,
        yaw_threshold_rad_s: float,
        max_dt_s: float,
        line_gain_rad_m: float = 0.0,
        max_cross_track_m: float = 1.0,
        enabled: bool = True,
    ) -> None:
        if not (gain_per_s >= 0.0 and max_error_rad > 0.0 and max_correction_rad_s > 0.0 and max_dt_s > 0.0):
            raise ControlError(
                "heading hold needs gain_per_s >= 0 and max_error_rad, max_correction_rad_s, max_dt_s > 0"
            )
        if not yaw_threshold_rad_s >= 0.0:
            raise ControlError(f"yaw_threshold_rad_s must be >= 0 rad/s, found {yaw_threshold_rad_s!r}")
        if not (line_gain_rad_m >= 0.0 and max_cross_track_m > 0.0):
            raise ControlError("heading hold needs line_gain_rad_m >= 0 and max_cross_track_m > 0")
        self.gain_per_s = gain_per_s
        self.max_error_rad = max_error_rad
        self.max_correction_rad_s = max_correction_rad_s
        self.yaw_threshold_rad_s = yaw_threshold_rad_s
        self.max_dt_s = max_dt_s
        self.line_gain_rad_m = line_gain_rad_m
        self.max_cross_track_m = max_cross_track_m
        self.enabled = enabled
        self.late_ticks = 0
        """Engaged updates whose dt exceeded max_dt_s (integrated over max_dt_s only)."""
        self._engaged = False
        self._error_rad = 0.0
        self._cross_track_m = 0.0

    @classmethod
    def from_settings(cls, settings: ControlSettings, *, max_dt_s: float) -> HeadingHold:
        """The ``control:`` section's heading hold (enabled by ``heading_hold``)."""
        return cls(
            gain_per_s=settings.heading_gain_per_s,
            max_error_rad=settings.heading_max_error_rad,
            max_correction_rad_s=settings.heading_max_correction_rad_s,
            yaw_threshold_rad_s=settings.heading_yaw_threshold_rad_s,
            max_dt_s=max_dt_s,
            line_gain_rad_m=settings.heading_line_gain_rad_m,
            max_cross_track_m=settings.heading_max_cross_track_m,
            enabled=settings.heading_hold,
        )

    @property
    def engaged(self) -> bool:
        return self._engaged

    @property
    def error_rad(self) -> float:
        """The accumulated heading error (0 when not engaged)."""
        return self._error_rad

    def holds(self, cmd_lin_m_s: float, cmd_yaw_rad_s: float) -> bool:
        """Whether these commands ask for a held heading: enabled, driving, and no yaw (below the threshold)."""
        no_yaw = abs(cmd_yaw_rad_s) <= ZERO_COMMAND or abs(cmd_yaw_rad_s) < self.yaw_threshold_rad_s
        return self.enabled and abs(cmd_lin_m_s) > ZERO_COMMAND and no_yaw

    def reset(self) -> None:
        """Drop the held heading: the next engaged tick takes the heading afresh."""
        self._engaged = False
        self._error_rad = 0.0
        self._cross_track_m = 0.0

    def update(
        self,
        cmd_lin_m_s: float,
        cmd_yaw_rad_s: float,
        est_yaw_rad_s: float,
        dt_s: float,
        *,
        est_lin_m_s: float = math.nan,
        est_side_m_s: float = 0.0,
    ) -> HeadingTerms:
        """One tick: the commands (m/s, rad/s), the estimated yaw rate (rad/s), dt_s since the previous tick and the
        estimated forward and side speeds (m/s; a non-finite forward speed: the offset is not advanced this tick, a
        non-finite side speed counts as 0)."""
        if not (math.isfinite(cmd_lin_m_s) and math.isfinite(cmd_yaw_rad_s)):
            raise ControlError(f"commands must be finite, found lin {cmd_lin_m_s!r}, yaw {cmd_yaw_rad_s!r}")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ControlError(f"dt must be a positive number of seconds, found {dt_s!r}")
        if not self.holds(cmd_lin_m_s, cmd_yaw_rad_s) or not math.isfinite(est_yaw_rad_s):
            self.reset()
            return HEADING_OFF
        if not self._engaged:
            self._engaged = True  # the heading now is the one to hold: no error yet
            return HeadingTerms(True, 0.0, 0.0)
        if dt_s > self.max_dt_s:
            self.late_ticks += 1
            dt_s = self.max_dt_s
        bound = self.max_error_rad
        self._error_rad = min(bound, max(-bound, self._error_rad + est_yaw_rad_s * dt_s))
        if self.line_gain_rad_m > 0.0 and math.isfinite(est_lin_m_s):
            side = self.max_cross_track_m
            side_m_s = est_side_m_s if math.isfinite(est_side_m_s) else 0.0
            moved = (est_lin_m_s * math.sin(self._error_rad) + side_m_s * math.cos(self._error_rad)) * dt_s
            self._cross_track_m = min(side, max(-side, self._cross_track_m + moved))
        limit = self.max_correction_rad_s
        target = self._error_rad + self.line_gain_rad_m * self._cross_track_m
        correction = min(limit, max(-limit, -self.gain_per_s * target))
        return HeadingTerms(True, self._error_rad, correction, self._cross_track_m)
