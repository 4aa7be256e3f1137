"""Conversions between SI quantities and the XM430-W350's register units (2.69 mA, 0.229 rpm, 4096 pulses/rev).

Pure arithmetic, no I/O, and nothing about the robot: which motor is a wheel or a winch, and how a rim speed or a
tendon length maps onto a motor, is :mod:`drivers.dynamixel.geometry`; how a value is laid out in bytes is
:func:`drivers.dynamixel.control_table.decode_register`. Motor units stay inside ``drivers/``: the Dynamixel
driver and the emulator use them, and everything the :class:`~drivers.interfaces.MotorBus` hands out is SI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from drivers.dynamixel.control_table import (
    CURRENT_UNIT_A,
    POSITION_UNIT_RAD,
    PRESENT_BLOCK_ADDRESS,
    PRESENT_BLOCK_SIZE,
    REGISTERS,
    VELOCITY_UNIT_RAD_S,
    decode_register,
)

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
    def from_block(cls, data: Sequence[int] | bytes) -> PresentValues:
        """Decode the Present Current/Velocity/Position block (addresses 126-135)."""
        if len(data) != PRESENT_BLOCK_SIZE:
            raise ValueError(f"present block: need {PRESENT_BLOCK_SIZE} bytes, got {len(data)}")
        return cls(
            current=decode_register(_CURRENT, data, _CURRENT.address - PRESENT_BLOCK_ADDRESS),
            velocity=decode_register(_VELOCITY, data, _VELOCITY.address - PRESENT_BLOCK_ADDRESS),
            position=decode_register(_POSITION, data, _POSITION.address - PRESENT_BLOCK_ADDRESS),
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


def velocity_units(rad_s: float, limit: int | None = None) -> int:
    """Nearest Goal/Velocity Limit value (0.229 rpm steps) for a finite angular velocity, within ±``limit``."""
    return _nearest(rad_s / VELOCITY_UNIT_RAD_S, limit)


def position_units(rad: float, limit: int | None = None) -> int:
    """Nearest position value (pulses, multi-turn) for a finite angle, within ±``limit``."""
    return _nearest(rad / POSITION_UNIT_RAD, limit)


def _nearest(units: float, limit: int | None) -> int:
    # Clamp before rounding: a finite command can still overflow to infinity on the way (1e308 m/s / 0.1 m).
    if math.isnan(units):
        raise ValueError("cannot convert NaN to motor units")
    if limit is not None:
        units = max(-limit, min(limit, units))
    if math.isinf(units):
        raise ValueError("cannot convert an infinite value to motor units without a limit")
    return round(units)
