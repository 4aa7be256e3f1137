"""The robot's motors by role: a wheel's rim speed and a winch's tendon length, to and from motor units.

Pure arithmetic, no I/O. Commands are checked here, before any conversion: a non-finite value raises
:class:`~drivers.errors.CommandError`, and a finite one beyond the motor's range is clamped to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.dynamixel.control_table import PULSES_PER_REV
from drivers.dynamixel.units import PresentValues, position_units, velocity_units
from drivers.errors import CommandError
from drivers.interfaces import WheelState, WinchState

EXTENDED_POSITION_LIMIT = 1_048_575
"""Goal Position range in extended-position mode (±256 turns), e-Manual."""


def require_finite(what: str, value: float) -> float:
    """``value`` as a float, or :class:`CommandError` if it is NaN, infinite or not a number at all."""
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"{what}: expected a number, got {value!r}") from exc
    if not math.isfinite(number):
        raise CommandError(f"{what}: expected a finite number, got {value!r}")
    return number


@dataclass(frozen=True, slots=True)
class WheelGeometry:
    """One wheel: rim speed (forward positive) ↔ motor velocity."""

    motor_id: int
    sign: int
    """+1 or -1: the motor direction that drives the robot forward."""
    radius_m: float

    def state(self, present: PresentValues) -> WheelState:
        return WheelState(
            velocity_m_s=self.sign * self.radius_m * present.velocity_rad_s,
            current_a=self.sign * present.current_a,
        )

    def goal_units(self, velocity_m_s: float, limit_units: int) -> int:
        """Goal Velocity for a rim speed, clamped to the Velocity Limit (the motor refuses a goal beyond it)."""
        velocity_m_s = require_finite(f"motor {self.motor_id} velocity_m_s", velocity_m_s)
        return velocity_units(self.sign * velocity_m_s / self.radius_m, limit_units)


@dataclass(frozen=True, slots=True)
class WinchGeometry:
    """One winch: tendon length = zero_length + sign × spool radius × (angle − zero angle).

    The angle is multi-turn. ``turn_offset`` (whole turns, kept by the bus) is added to the motor's own position
    register: a reboot drops the motor's turn count, and the bus puts it back in software (see
    :meth:`drivers.dynamixel.bus.DynamixelBus.reboot`).
    """

    motor_id: int
    sign: int
    spool_radius_m: float
    zero_position_rad: float
    zero_length_m: float

    def state(self, present: PresentValues, turn_offset: int = 0) -> WinchState:
        position_rad = present.position_rad + 2.0 * math.pi * turn_offset
        angle_from_zero = position_rad - self.zero_position_rad
        return WinchState(
            tendon_length_m=self.zero_length_m + self.sign * self.spool_radius_m * angle_from_zero,
            tendon_rate_m_s=self.sign * self.spool_radius_m * present.velocity_rad_s,
            current_a=present.current_a,
        )

    def goal_units(self, tendon_length_m: float, turn_offset: int = 0) -> int:
        """Goal Position (pulses, multi-turn, in the motor's own count) for a tendon length, clamped to the
        extended-position range."""
        tendon_length_m = require_finite(f"motor {self.motor_id} tendon_length_m", tendon_length_m)
        # sign is ±1, so it is its own inverse.
        angle = self.zero_position_rad + self.sign * (tendon_length_m - self.zero_length_m) / self.spool_radius_m
        angle -= 2.0 * math.pi * turn_offset
        return position_units(angle, EXTENDED_POSITION_LIMIT)


def turns_lost(position_before: int, position_after: int) -> int:
    """Whole turns a motor's multi-turn position dropped between two reads (a reboot keeps only the last turn)."""
    return round((position_before - position_after) / PULSES_PER_REV)
