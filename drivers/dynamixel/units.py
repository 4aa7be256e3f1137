"""Conversions between the robot's SI quantities and the XM430-W350's register units.

Everything here is pure arithmetic on integers the way the control table stores them; no I/O. The bus driver is
the only user: motor units never travel further than this module and :mod:`drivers.dynamixel.bus`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from drivers.dynamixel.control_table import (
    CURRENT_UNIT_A,
    POSITION_UNIT_RAD,
    PRESENT_BLOCK_ADDRESS,
    PRESENT_BLOCK_SIZE,
    REGISTERS,
    VELOCITY_UNIT_RAD_S,
    Register,
)
from drivers.interfaces import WheelState, WinchState

EXTENDED_POSITION_LIMIT = 1_048_575
"""Goal Position range in extended-position mode (±256 turns), e-Manual."""


def decode(register: Register, data: Sequence[int], offset: int = 0) -> int:
    """The register's value from little-endian bytes (the SDK hands out unsigned ints; signed fields need this)."""
    raw = bytes(data[offset : offset + register.size])
    if len(raw) != register.size:
        raise ValueError(f"{register.name}: need {register.size} bytes, got {len(raw)}")
    return int.from_bytes(raw, "little", signed=register.signed)


def encode(register: Register, value: int) -> list[int]:
    """Little-endian bytes of ``value`` for ``register`` (two's complement for signed fields)."""
    return list(int(value).to_bytes(register.size, "little", signed=register.signed))


_CURRENT = REGISTERS["present_current"]
_VELOCITY = REGISTERS["present_velocity"]
_POSITION = REGISTERS["present_position"]


@dataclass(frozen=True, slots=True)
class PresentValues:
    """One motor's slice of the per-tick read, still in motor units."""

    current: int
    velocity: int
    position: int

    @classmethod
    def from_block(cls, data: Sequence[int]) -> PresentValues:
        """Decode the Present Current/Velocity/Position block (addresses 126-135)."""
        if len(data) != PRESENT_BLOCK_SIZE:
            raise ValueError(f"present block: need {PRESENT_BLOCK_SIZE} bytes, got {len(data)}")
        return cls(
            current=decode(_CURRENT, data, _CURRENT.address - PRESENT_BLOCK_ADDRESS),
            velocity=decode(_VELOCITY, data, _VELOCITY.address - PRESENT_BLOCK_ADDRESS),
            position=decode(_POSITION, data, _POSITION.address - PRESENT_BLOCK_ADDRESS),
        )

    @property
    def current_a(self) -> float:
        return self.current * CURRENT_UNIT_A

    @property
    def velocity_rad_s(self) -> float:
        return self.velocity * VELOCITY_UNIT_RAD_S

    @property
    def position_rad(self) -> float:
        return self.position * POSITION_UNIT_RAD


def velocity_units(rad_s: float) -> int:
    """Nearest Goal/Velocity Limit value (0.229 rpm steps) for an angular velocity."""
    return round(rad_s / VELOCITY_UNIT_RAD_S)


def clamp(value: int, limit: int) -> int:
    return max(-limit, min(limit, value))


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
        """Goal Velocity for a rim speed, clamped to the Velocity Limit (the motor ignores a goal beyond it)."""
        return clamp(velocity_units(self.sign * velocity_m_s / self.radius_m), limit_units)


@dataclass(frozen=True, slots=True)
class WinchGeometry:
    """One winch: tendon length = zero_length + sign × spool radius × (angle − zero angle)."""

    motor_id: int
    sign: int
    spool_radius_m: float
    zero_position_rad: float
    zero_length_m: float

    def state(self, present: PresentValues) -> WinchState:
        angle_from_zero = present.position_rad - self.zero_position_rad
        return WinchState(
            tendon_length_m=self.zero_length_m + self.sign * self.spool_radius_m * angle_from_zero,
            tendon_rate_m_s=self.sign * self.spool_radius_m * present.velocity_rad_s,
            current_a=present.current_a,
        )

    def goal_units(self, tendon_length_m: float) -> int:
        """Goal Position (pulses, multi-turn) for a tendon length, clamped to the extended-position range."""
        # sign is ±1, so it is its own inverse.
        angle = self.zero_position_rad + self.sign * (tendon_length_m - self.zero_length_m) / self.spool_radius_m
        return clamp(round(angle / POSITION_UNIT_RAD), EXTENDED_POSITION_LIMIT)
