"""Finding the motors on a bus and describing each one in SI units (what ``goatd probe motors`` shows).

Works on any Protocol 2.0 bus the link can open, configured or not: it only pings and reads.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from drivers.dynamixel.control_table import (
    MAX_ID,
    REGISTERS,
    XM430_W350_MODEL,
    OperatingMode,
    hardware_error_names,
)
from drivers.dynamixel.link import MotorLink
from drivers.dynamixel.units import PresentValues
from drivers.errors import MotorCorruptReply, MotorError, MotorNoReply

ALL_IDS = range(MAX_ID + 1)
READ_ATTEMPTS = 3
"""Tries per register read: a probe runs on unknown adapters, where a lost reply is no reason to give up."""

MODEL_NAMES = {XM430_W350_MODEL: "XM430-W350"}


@dataclass(frozen=True, slots=True)
class MotorReport:
    """One motor as found on the bus; ``problem`` says what could not be read (the other fields are then None)."""

    motor_id: int
    model_number: int
    model_name: str
    firmware_version: int | None = None
    operating_mode: str | None = None
    torque_enabled: bool | None = None
    hardware_error: tuple[str, ...] | None = None
    current_a: float | None = None
    velocity_rad_s: float | None = None
    position_rad: float | None = None
    problem: str | None = None


def find_motors(link: MotorLink, ids: Iterable[int] | None = None) -> dict[int, tuple[int, int | None]]:
    """``{id: (model number, firmware or None)}`` of the motors that answer.

    With ``ids``, each is pinged in turn. Without, one broadcast ping; if it finds nothing or its replies were
    garbled (colliding adapters, a motor with a wrong baud rate), every ID 0-252 is pinged in turn.
    """
    if ids is None:
        found, intact = link.broadcast_ping()
        if found and intact:
            return {i: (model, firmware) for i, (model, firmware) in sorted(found.items())}
        ids = ALL_IDS
    motors: dict[int, tuple[int, int | None]] = {}
    for motor_id in ids:
        try:
            motors[motor_id] = (link.ping(motor_id), None)
        except (MotorNoReply, MotorCorruptReply):
            continue
    return motors


def describe(link: MotorLink, motor_id: int, model_number: int, firmware: int | None = None) -> MotorReport:
    """Read one motor's identity, mode and present state."""
    name = MODEL_NAMES.get(model_number, "unknown model")
    try:
        if firmware is None:
            firmware = _read(link, motor_id, "firmware_version")
        mode = _read(link, motor_id, "operating_mode")
        torque = _read(link, motor_id, "torque_enable")
        status = _read(link, motor_id, "hardware_error_status")
        present = PresentValues(
            current=_read(link, motor_id, "present_current"),
            velocity=_read(link, motor_id, "present_velocity"),
            position=_read(link, motor_id, "present_position"),
        )
    except MotorError as exc:
        return MotorReport(motor_id, model_number, name, firmware, problem=str(exc))
    return MotorReport(
        motor_id=motor_id,
        model_number=model_number,
        model_name=name,
        firmware_version=firmware,
        operating_mode=_mode_name(mode),
        torque_enabled=bool(torque),
        hardware_error=hardware_error_names(status),
        current_a=present.current_a,
        velocity_rad_s=present.velocity_rad_s,
        position_rad=present.position_rad,
    )


def _read(link: MotorLink, motor_id: int, register: str) -> int:
    for _ in range(READ_ATTEMPTS - 1):
        try:
            return link.read(motor_id, REGISTERS[register])
        except (MotorNoReply, MotorCorruptReply):
            continue
    return link.read(motor_id, REGISTERS[register])


def _mode_name(value: int) -> str:
    try:
        return OperatingMode(value).name.lower().replace("_", " ")
    except ValueError:
        return f"mode {value}"
