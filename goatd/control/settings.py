"""The ``control:`` configuration section: loop rate, the feedforward PID, width W, limits, safety times, shapes.

Units are SI and in the names. The PID gains come in named profiles (``profile`` picks one of ``profiles``):
``paper``, the paper's (Yuryev et al., §II-D, eq. 3) and the default, and ``tuned``, stiffer ones for the same
equations; each with the wind-down α its gains are meant with. ``forward`` / ``yaw`` / ``wind_down``, when set,
replace one loop's gains or the α of the chosen profile;
:attr:`ControlSettings.gains` is what is in force. Gains are per control step at the paper's 20 Hz:
``pid_reference_rate_hz`` says at which rate they mean what they say, and :mod:`goatd.control.pid` rescales the
integral and derivative by the real ``dt`` so that the same gains give the same behaviour in time at 100 Hz or on
a late tick.

``heading_hold`` and its ``heading_*`` keys are the outer heading loop of :mod:`goatd.control.heading` (off by
default: the paper's controller as published).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from drivers.dynamixel.settings import WheelsSettings
from goatd.base.schema import setting
from goatd.control import ControlError
from goatd.control.gains import PROFILE_NAMES, GainProfile, PidGainsSettings, ProfilesSettings

SHAPE_NAMES: tuple[str, ...] = ("circle", "rover", "intermediate", "sphere")
"""The named shapes a morph command may ask for (paper Table I: A circle, B rover, C sphere, D intermediate)."""


@dataclass(frozen=True, slots=True)
class ShapesSettings:
    """Named shapes as winch tendon lengths (left, right). The defaults are the simulated robot's
    (bench/model/shapes.py, rounded to the millimetre); the real robot's are measured on it."""

    circle: tuple[float, ...] = setting(
        (1.726, 1.726), unit="m", doc="(A) circle: tendon lengths left, right; the rods alone hold the ring"
    )
    rover: tuple[float, ...] = setting((1.12, 1.12), unit="m", doc="(B) rover: tendon lengths left, right (W 0.5 m)")
    intermediate: tuple[float, ...] = setting(
        (0.80, 0.80), unit="m", doc="(D) intermediate saddle: tendon lengths left, right"
    )
    sphere: tuple[float, ...] = setting((0.63, 0.63), unit="m", doc="(C) sphere: tendon lengths left, right")

    def problems(self) -> list[tuple[str, str]]:
        """Cross-field rule: a shape is exactly two tendon lengths, left then right."""
        return [
            (name, f"expected two tendon lengths [left, right], found {len(getattr(self, name))} value(s)")
            for name in SHAPE_NAMES
            if len(getattr(self, name)) != 2
        ]

    def tendons_m(self, name: str) -> tuple[float, float]:
        """(left, right) tendon lengths of a named shape; KeyError for an unknown name."""
        if name not in SHAPE_NAMES:
            raise KeyError(name)
        left, right = getattr(self, name)
        return (left, right)


@dataclass(frozen=True, slots=True)
class ControlSettings:
    rate_hz: float = setting(
        20.0,
        unit="Hz",
        doc="control loop rate (absolute deadlines); the paper runs 20 Hz, 100 and 200 Hz hold",
        ge=1.0,
        le=200.0,
    )
    pid_enabled: bool = setting(
        True, doc="run the feedforward PID (eq. 3); false sends the command as is (feed-forward only)"
    )
    pid_reference_rate_hz: float = setting(
        20.0,
        unit="Hz",
        doc=(
            "rate at which ki, kd and wind-down α are per step (the paper's 20 Hz); other rates and late ticks "
            "rescale the sum and the difference by dt, so the behaviour in time is the same"
        ),
        ge=1.0,
        le=200.0,
    )
    wind_down: float | None = setting(
        None,
        doc=(
            "wind-down α of eq. 3 replacing the chosen profile's (each step the integral's past errors are "
            "multiplied by α; 1 = plain sum); null: the profile's"
        ),
        ge=0.0,
        le=1.0,
    )
    profile: str = setting(
        "paper",
        doc="which of profiles holds the PID gains in force: paper (the default) or tuned",
        choices=PROFILE_NAMES,
    )
    profiles: ProfilesSettings = setting(ProfilesSettings, doc="the named gain profiles, each both loops' gains and α")
    forward: PidGainsSettings | None = setting(
        None,
        doc="forward-velocity gains replacing the chosen profile's (all four keys); null: the profile's",
    )
    yaw: PidGainsSettings | None = setting(
        None, doc="yaw-rate gains replacing the chosen profile's (all four keys); null: the profile's"
    )
    derivative_filter_s: float = setting(
        0.0,
        unit="s",
        doc=(
            "time constant of a first-order low-pass on the derivative (on the measured velocity); "
            "0 = the paper's plain one-step difference"
        ),
        ge=0.0,
        le=5.0,
    )
    zero_command_idle: bool = setting(
        True,
        doc=(
            "with both commands zero the PID idles (output exactly zero, integral cleared), so estimator bias "
            "at rest never creeps the wheels; false applies eq. 3 at zero command too"
        ),
    )
    integral_reset_on_sign_change: bool = setting(
        True,
        doc=(
            "a command whose sign differs from the previous tick's (zero counting as a sign of its own) starts that "
            "loop's integral afresh: a sum built for a turn would otherwise keep the robot turning after the turn "
            "command ends, for as long as the wind-down's memory; false: eq. 3's sum runs on across commands"
        ),
    )
    heading_hold: bool = setting(
        False,
        doc=(
            "driving with a zero yaw command (below heading_yaw_threshold_rad_s), hold the heading integrated "
            "from the estimated yaw rate (goatd.control.heading); false: the paper's controller"
        ),
    )
    heading_gain_per_s: float = setting(
        1.0,
        unit="1/s",
        doc="k_h: heading hold adds a yaw-rate correction of -k_h x the heading error (rad/s per rad)",
        ge=0.0,
        le=20.0,
    )
    heading_max_error_rad: float = setting(
        0.5, unit="rad", doc="the accumulated heading error is clamped to +-this", gt=0.0, le=math.pi
    )
    heading_max_correction_rad_s: float = setting(
        0.3, unit="rad/s", doc="heading hold's yaw-rate correction is clamped to +-this", gt=0.0, le=10.0
    )
    heading_line_gain_rad_m: float = setting(
        1.0,
        unit="rad/m",
        doc="k_y: heading hold also steers back to the line it began on, the held heading shifted by -k_y x the "
        "cross-track offset dead-reckoned from the estimated speed and heading; 0: the heading alone",
        ge=0.0,
        le=20.0,
    )
    heading_max_cross_track_m: float = setting(
        1.0, unit="m", doc="heading hold's dead-reckoned cross-track offset is clamped to +-this", gt=0.0, le=10.0
    )
    heading_yaw_threshold_rad_s: float = setting(
        0.02,
        unit="rad/s",
        doc="a yaw command below this in magnitude counts as zero (heading held); at or above it the hold is dropped",
        ge=0.0,
        le=1.0,
    )
    gyro_correction_s: float = setting(
        1.0,
        unit="s",
        doc="time constant of each of the two low-pass stages through which the estimated rotation about the "
        "vertical follows the payload gyro's slow part (the payload sways but cannot turn away from the frame for "
        "good: goatd.daemon.estimate); 95 % of a step in 4.7 of it; 0 = the network alone",
        ge=0.0,
        le=30.0,
    )
    gyro_correction_max_rad_s: float = setting(
        0.3,
        unit="rad/s",
        doc="the gyro correction is clamped to ±this: a gyro gone wrong moves the estimate by no more",
        ge=0.0,
        le=2.0,
    )
    width_mode: str = setting(
        "estimated",
        doc="width W for wheel mixing (eq. 4): estimated (eq. 5, from the frame points) or fixed (fixed_width_m)",
        choices=("estimated", "fixed"),
    )
    fixed_width_m: float = setting(
        0.5, unit="m", doc="W in fixed mode (the paper's comparison: 0.5 m, the rover's width)", gt=0.0, le=3.0
    )
    fallback_width_m: float = setting(
        0.5,
        unit="m",
        doc="W used when the estimate is non-finite or implausible and no good estimate has been seen yet",
        gt=0.0,
        le=3.0,
    )
    min_width_m: float = setting(
        0.1, unit="m", doc="smallest plausible estimated W; below it the estimate is rejected", gt=0.0, le=3.0
    )
    max_width_m: float = setting(
        1.5, unit="m", doc="largest plausible estimated W; above it the estimate is rejected", gt=0.0, le=3.0
    )
    max_lin_m_s: float = setting(
        0.4, unit="m/s", doc="velocity commands' forward speed is clamped to ±this", gt=0.0, le=2.0
    )
    max_yaw_rad_s: float = setting(
        1.0, unit="rad/s", doc="velocity commands' yaw rate is clamped to ±this", gt=0.0, le=10.0
    )
    max_wheel_speed_m_s: float | None = setting(
        None,
        unit="m/s",
        doc=(
            "rim speed limit after mixing; null: the motors' own, wheels.velocity_limit_rad_s × radius_m "
            "(a value above that is capped to it)"
        ),
        gt=0.0,
        le=10.0,
    )
    max_accel_m_s2: float = setting(
        1.0,
        unit="m/s^2",
        doc="rim acceleration limit: a wheel's command changes by at most this × dt per tick (also the stop ramp)",
        gt=0.0,
        le=20.0,
    )
    command_timeout_s: float = setting(
        0.5,
        unit="s",
        doc="no velocity command for this long: the wheels ramp to zero and a fault is flagged",
        gt=0.0,
        le=10.0,
    )
    imu_stale_s: float = setting(0.05, unit="s", doc="an IMU sample older than this is flagged stale", gt=0.0, le=10.0)
    imu_stop_s: float = setting(
        0.25,
        unit="s",
        doc="an IMU sample older than this stops the wheels (ramp) until samples return",
        gt=0.0,
        le=10.0,
    )
    read_grace_s: float = setting(
        0.012,
        unit="s",
        doc=(
            "a motor read that fails or is missed (motors.read, .timeout, .busy) within this long of the last good "
            "one keeps the wheels on their last goals instead of holding them at zero: a 100-200 Hz loop rides "
            "through one lost reply, while at 20 Hz every miss holds; 0: every miss holds"
        ),
        ge=0.0,
        le=0.1,
    )
    morph_rate_m_s: float = setting(
        0.05,
        unit="m/s",
        doc="winch targets move towards a morph command at most this fast (per tendon)",
        gt=0.0,
        le=1.0,
    )
    min_tendon_m: float = setting(
        0.5, unit="m", doc="shortest tendon length a morph command may ask for", ge=0.0, le=5.0
    )
    max_tendon_m: float = setting(
        1.8, unit="m", doc="longest tendon length a morph command may ask for", gt=0.0, le=5.0
    )
    shapes: ShapesSettings = setting(ShapesSettings, doc="named shapes for morph commands, as tendon lengths")

    @property
    def period_s(self) -> float:
        """Nominal control period."""
        return 1.0 / self.rate_hz

    @property
    def gains(self) -> GainProfile:
        """The gains in force: the chosen profile's, each loop and the wind-down replaced by ``forward`` / ``yaw``
        / ``wind_down`` where set."""
        chosen: GainProfile = getattr(self.profiles, self.profile)
        return GainProfile(
            forward=chosen.forward if self.forward is None else self.forward,
            yaw=chosen.yaw if self.yaw is None else self.yaw,
            wind_down=chosen.wind_down if self.wind_down is None else self.wind_down,
        )

    def gains_sources(self) -> dict[str, str]:
        """Which key of the section each loop's gains and the wind-down in force come from: ``{"forward":
        "profiles.paper.forward", "yaw": "yaw", "wind_down": "profiles.paper.wind_down"}`` and the like."""
        return {
            key: key if getattr(self, key) is not None else f"profiles.{self.profile}.{key}"
            for key in ("forward", "yaw", "wind_down")
        }

    def gains_summary(self) -> str:
        """One line: the gains in force and where each loop's come from (what ``goatd check-config`` shows)."""
        gains, sources = self.gains, self.gains_sources()
        parts = [
            f"{loop} kp {g.kp:g} ki {g.ki:g} kd {g.kd:g} integral_limit {g.integral_limit:g} (control.{sources[loop]})"
            for loop, g in (("forward", gains.forward), ("yaw", gains.yaw))
        ]
        parts.append(f"wind_down {gains.wind_down:g} (control.{sources['wind_down']})")
        hold = "on" if self.heading_hold else "off"
        return f"PID gains in force, profile {self.profile}: {'; '.join(parts)}; heading hold {hold}"

    def morph_target_m(
        self, *, shape: str | None = None, tendon_m: Sequence[float] | None = None
    ) -> tuple[float, float]:
        """A morph command's (left, right) winch targets: a named shape, or two tendon lengths within
        [min_tendon_m, max_tendon_m]. Anything else raises ControlError, so the caller can reject and count it."""
        if (shape is None) == (tendon_m is None):
            raise ControlError("a morph command names a shape or gives two tendon lengths, not both or neither")
        if shape is not None:
            if shape not in SHAPE_NAMES:
                raise ControlError(f"unknown shape {shape!r} (expected one of: {', '.join(SHAPE_NAMES)})")
            return self.shapes.tendons_m(shape)
        assert tendon_m is not None
        lengths = tuple(tendon_m)
        if len(lengths) != 2 or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in lengths
        ):
            raise ControlError(f"expected two tendon lengths [left, right] in m, found {list(lengths)!r}")
        if not all(self.min_tendon_m <= x <= self.max_tendon_m for x in lengths):
            raise ControlError(
                f"tendon lengths must be in [{self.min_tendon_m}, {self.max_tendon_m}] m, found {list(lengths)}"
            )
        return float(lengths[0]), float(lengths[1])

    def problems(self) -> list[tuple[str, str]]:
        """Cross-field rules between the keys of this section."""
        found: list[tuple[str, str]] = []
        if self.min_width_m >= self.max_width_m:
            found.append(("min_width_m", f"expected < max_width_m {self.max_width_m}, found {self.min_width_m}"))
        elif not self.min_width_m <= self.fallback_width_m <= self.max_width_m:
            found.append(
                (
                    "fallback_width_m",
                    f"expected a plausible width in [{self.min_width_m}, {self.max_width_m}] m, "
                    f"found {self.fallback_width_m}",
                )
            )
        if self.max_wheel_speed_m_s is not None and self.max_lin_m_s > self.max_wheel_speed_m_s:
            found.append(
                (
                    "max_lin_m_s",
                    f"expected at most max_wheel_speed_m_s {self.max_wheel_speed_m_s}, found {self.max_lin_m_s}",
                )
            )
        if self.command_timeout_s < 2.0 * self.period_s:
            found.append(
                (
                    "command_timeout_s",
                    f"expected >= two control periods ({2.0 * self.period_s:g} s), found {self.command_timeout_s}",
                )
            )
        if self.heading_hold and not self.pid_enabled:
            found.append(("heading_hold", "expected pid_enabled true: heading hold acts through the yaw loop"))
        if self.heading_max_correction_rad_s > self.max_yaw_rad_s:
            found.append(
                (
                    "heading_max_correction_rad_s",
                    f"expected at most max_yaw_rad_s {self.max_yaw_rad_s}, found {self.heading_max_correction_rad_s}",
                )
            )
        if self.heading_yaw_threshold_rad_s >= self.max_yaw_rad_s:
            found.append(
                (
                    "heading_yaw_threshold_rad_s",
                    f"expected < max_yaw_rad_s {self.max_yaw_rad_s}, found {self.heading_yaw_threshold_rad_s}",
                )
            )
        if self.imu_stop_s < self.imu_stale_s:
            found.append(("imu_stop_s", f"expected at least imu_stale_s {self.imu_stale_s}, found {self.imu_stop_s}"))
        if self.min_tendon_m >= self.max_tendon_m:
            found.append(("min_tendon_m", f"expected < max_tendon_m {self.max_tendon_m}, found {self.min_tendon_m}"))
        else:
            for name in SHAPE_NAMES:
                lengths = getattr(self.shapes, name)
                if not all(self.min_tendon_m <= x <= self.max_tendon_m for x in lengths):
                    found.append(
                        (
                            f"shapes.{name}",
                            f"expected tendon lengths in [{self.min_tendon_m}, {self.max_tendon_m}] m, "
                            f"found {list(lengths)}",
                        )
                    )
        return found


def rim_speed_limit_m_s(control: ControlSettings, wheels: WheelsSettings) -> float:
    """The rim speed no wheel command may exceed: the motors' Velocity Limit as a rim speed, or the control
    section's lower limit where one is set (a higher one could not be obeyed by the motors anyway)."""
    motor_limit_m_s = wheels.velocity_limit_rad_s * wheels.radius_m
    if control.max_wheel_speed_m_s is None:
        return motor_limit_m_s
    return min(control.max_wheel_speed_m_s, motor_limit_m_s)
