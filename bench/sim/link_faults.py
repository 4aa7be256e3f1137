"""Faults of the links between the simulated robot and the daemon: the motor bus and the IMU's serial line.

Physical faults (a tendon off, a weak wheel, a knock) belong to the robot and to scenarios
(:class:`bench.sim.scenario.Fault`); these belong to the emulators behind the pseudo-terminals, so they exist
only where the emulators do: in ``goatd sim``, commanded on ``goat/<robot.id>/sim/fault`` like the physical ones.
A link fault is applied at once, from the caller's thread (the emulators' injectors are thread-safe).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from drivers.dynamixel.control_table import HARDWARE_ERROR_BITS
from drivers.dynamixel.settings import MotorsSettings
from drivers.fake.mti import FakeMti
from drivers.fake.xm430 import FakeXM430Bus
from goatd.base.layout import WHEELS, WINCHES
from goatd.base.schema import exactly_one_field, setting

MOTOR_ROLES = tuple(f"wheel.{w}" for w in WHEELS) + tuple(f"winch.{w}" for w in WINCHES)
ERROR_NAMES = {name.removesuffix(" error").replace(" ", "_"): bit for bit, name in HARDWARE_ERROR_BITS.items()}
"""Hardware Error Status bits by short name: input_voltage, overheating, motor_encoder, electrical_shock, overload."""


@dataclass(frozen=True, slots=True)
class HardwareErrorFault:
    motor: str = setting(doc="which motor, by role", choices=MOTOR_ROLES)
    error: str = setting(doc="which Hardware Error Status bit it raises", choices=tuple(ERROR_NAMES))


@dataclass(frozen=True, slots=True)
class LinkFault:
    motors_silent: bool | None = setting(
        None, doc="true: every motor stops answering (a broken TX line; goals still obeyed); false: they answer again"
    )
    hardware_error: HardwareErrorFault | None = setting(
        None, doc="a motor raises a hardware error: torque off until it is rebooted, as on the XM430"
    )
    imu_mute_s: float | None = setting(
        None, unit="s", doc="the IMU sends nothing for this long (its samples are lost), then streams on", gt=0.0, le=60
    )
    imu_bad_checksums: int | None = setting(None, doc="the next this many IMU frames fail their checksum", ge=1, le=1e4)
    motor_silent: str | None = setting(
        None,
        doc="this motor (by role) stops answering; motors_silent: false makes it answer again",
        choices=MOTOR_ROLES,
    )
    crc_errors: int | None = setting(None, doc="the next this many replies of every motor fail their CRC", ge=1, le=1e4)
    crc_errors_s: float | None = setting(
        None,
        unit="s",
        doc="every reply of every motor fails its CRC for this long (a noise burst); 0 ends it",
        ge=0.0,
        le=60.0,
    )
    late_replies_s: float | None = setting(
        None,
        unit="s",
        doc="every motor answers this much later than its Return Delay Time; 0 restores it",
        ge=0.0,
        le=1.0,
    )
    stray_replies: int | None = setting(
        None,
        doc="this many well-formed replies nobody asked for (a babbling device), with the next reply",
        ge=1,
        le=100,
    )
    motors_disconnect: bool | None = setting(
        None, doc="true: the motor bus's pty closes for good, as when the USB adapter is pulled (motors stay powered)"
    )
    imu_garbage: int | None = setting(None, doc="this many random bytes into the IMU's stream", ge=1, le=1e6)
    imu_disconnect: bool | None = setting(None, doc="true: the IMU's pty closes for good, as when its cable is pulled")

    def problems(self) -> list[tuple[str, str]]:
        return exactly_one_field(self, "(link fault)")


def is_link_fault(data: Any) -> bool:
    """Whether a fault message (already parsed JSON) names a link fault rather than a physical one."""
    names = {f.name for f in dataclasses.fields(LinkFault)}
    return isinstance(data, Mapping) and bool(data) and set(data) <= names


def motor_id(motors: MotorsSettings, role: str) -> int:
    kind, name = role.split(".", 1)
    group = motors.wheels if kind == "wheel" else motors.winches
    return int(getattr(group, name).id)


def apply(fault: LinkFault, bus: FakeXM430Bus, mti: FakeMti, motors: MotorsSettings) -> None:
    if fault.motors_silent is not None:
        for role in MOTOR_ROLES:
            bus.faults.silence(motor_id(motors, role), fault.motors_silent)
    elif fault.hardware_error is not None:
        bit = ERROR_NAMES[fault.hardware_error.error]
        bus.faults.set_hardware_error(motor_id(motors, fault.hardware_error.motor), 1 << bit)
    elif fault.imu_mute_s is not None:
        mti.mute(fault.imu_mute_s)
    elif fault.imu_bad_checksums is not None:
        mti.bad_checksums(fault.imu_bad_checksums)
    elif fault.motor_silent is not None:
        bus.faults.silence(motor_id(motors, fault.motor_silent), True)
    elif fault.crc_errors is not None:
        for role in MOTOR_ROLES:
            bus.faults.corrupt_crc(motor_id(motors, role), fault.crc_errors)
    elif fault.crc_errors_s is not None:
        for role in MOTOR_ROLES:
            bus.faults.corrupt_crc_for(motor_id(motors, role), fault.crc_errors_s)
    elif fault.late_replies_s is not None:
        for role in MOTOR_ROLES:
            bus.faults.delay_replies(motor_id(motors, role), fault.late_replies_s)
    elif fault.stray_replies is not None:
        bus.faults.stray_replies(motor_id(motors, MOTOR_ROLES[0]), fault.stray_replies)
    elif fault.motors_disconnect:
        bus.faults.disconnect()
    elif fault.imu_garbage is not None:
        mti.garbage_burst(fault.imu_garbage)
    elif fault.imu_disconnect:
        mti.disconnect()
