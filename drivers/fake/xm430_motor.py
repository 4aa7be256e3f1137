"""One emulated XM430-W350: its control table and the rules its firmware applies to reads and writes.

Behaviour follows the e-Manual (XM430-W350 and Protocol 2.0 pages). Where the manual is silent, the choice made
here is marked UNVERIFIED: it has not been compared with a real motor.

Not thread-safe: :class:`drivers.fake.xm430.FakeXM430Bus` calls it under its lock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from drivers.dynamixel.control_table import (
    BUS_WATCHDOG_UNIT_S,
    CONTROL_TABLE_SIZE,
    CURRENT_UNIT_A,
    INDIRECT_BLOCKS,
    POSITION_UNIT_RAD,
    REGISTERS,
    RETURN_DELAY_UNIT_S,
    VELOCITY_UNIT_RAD_S,
    XM430_W350,
    OperatingMode,
    Register,
    StatusError,
    decode_register,
    encode_register,
    register_at,
)
from drivers.fake.motor_plant import MotorCommand, MotorPresent

# The error numbers the emulated firmware answers with, by their short names.
OK: Final = StatusError.OK
RESULT_FAIL: Final = StatusError.RESULT_FAIL
INSTRUCTION_ERROR: Final = StatusError.INSTRUCTION_ERROR
DATA_RANGE_ERROR: Final = StatusError.DATA_RANGE_ERROR
DATA_LENGTH_ERROR: Final = StatusError.DATA_LENGTH_ERROR
DATA_LIMIT_ERROR: Final = StatusError.DATA_LIMIT_ERROR
ACCESS_ERROR: Final = StatusError.ACCESS_ERROR

_GOAL_REGISTERS: Final = frozenset({"goal_pwm", "goal_current", "goal_velocity", "goal_position"})
_OPERATING_MODES: Final = frozenset(int(m) for m in OperatingMode)
_CLEAR_MULTI_TURN: Final = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))
_TURN_RAD: Final = 2.0 * math.pi
_WATCHDOG_TRIPPED: Final = -1
_VELOCITY_LIMIT_MAX: Final = 1023
_RETURN_DELAY_MAX: Final = 254

_Lookup = Callable[[str], int]
"""A register's value by name, in the table as a pending write would leave it."""


@dataclass(frozen=True, slots=True)
class ReadResult:
    error: int
    data: bytes


class FakeXM430:
    """Control table and firmware rules of one motor.

    The bus keeps physics out of here: it asks :meth:`command` for what the motor is told to do and hands back
    the plant's answer through :meth:`apply_present`.
    """

    def __init__(self, motor_id: int, *, model_number: int, firmware_version: int) -> None:
        self.motor_id = motor_id
        self._table = bytearray(CONTROL_TABLE_SIZE)
        for register in XM430_W350:
            self._put(register, register.default)
        self._reset_indirect_addresses()
        self._put(REGISTERS["model_number"], model_number)
        self._put(REGISTERS["firmware_version"], firmware_version)
        self._put(REGISTERS["id"], motor_id)
        # Added to the shaft angle so that Reboot and Clear can drop the multi-turn count.
        self._turn_offset_rad = 0.0
        self._shaft_position_rad = 0.0
        self._registered: tuple[int, bytes] | None = None

    # --- registers by name ---------------------------------------------------------------------------------

    def value(self, name: str) -> int:
        register = REGISTERS[name]
        return decode_register(register, self._table, register.address)

    def set_value(self, name: str, value: int) -> None:
        """Store a value with no access rule applied (the bench's and tests' backdoor)."""
        self._put(REGISTERS[name], value)

    def _put(self, register: Register, value: int) -> None:
        # Saturated, as the firmware stores a physical quantity that outgrows its register.
        self._table[register.address : register.address + register.size] = encode_register(
            register, value, saturate=True
        )

    @property
    def hardware_error(self) -> int:
        return self.value("hardware_error_status")

    @property
    def status_return_level(self) -> int:
        return self.value("status_return_level")

    @property
    def return_delay_s(self) -> float:
        return self.value("return_delay_time") * RETURN_DELAY_UNIT_S

    @property
    def firmware_version(self) -> int:
        return self.value("firmware_version")

    @property
    def model_number(self) -> int:
        return self.value("model_number")

    def error_byte(self, error: int) -> int:
        """A status packet's error byte: the error number, plus the alert bit while register 70 is non-zero."""
        return error | (0x80 if self.hardware_error else 0)

    # --- instructions --------------------------------------------------------------------------------------

    def read(self, address: int, length: int) -> ReadResult:
        if length <= 0 or address + length > CONTROL_TABLE_SIZE:
            return ReadResult(DATA_RANGE_ERROR, b"")
        # Reserved bytes read as 0 (block reads across them are routine); indirect data reads its target.
        data = bytes(self._table[self._target(a)] for a in range(address, address + length))
        return ReadResult(OK, data)

    def write(self, address: int, data: bytes) -> int:
        """Apply a Write; on any error nothing is written and the error number is returned."""
        if not data or address + len(data) > CONTROL_TABLE_SIZE:
            return DATA_RANGE_ERROR
        candidate = bytearray(self._table)
        written: set[int] = set()
        for offset, byte in enumerate(data):
            target = self._target(address + offset)
            candidate[target] = byte
            written.add(target)
        error = self._check_write(candidate, written)
        if error == OK:
            self._table = candidate
        return error

    def reg_write(self, address: int, data: bytes) -> int:
        """Hold a write until Action (checked then, like the firmware's registered instruction)."""
        if not data or address + len(data) > CONTROL_TABLE_SIZE:
            return DATA_RANGE_ERROR
        self._registered = (address, data)
        self._put(REGISTERS["registered_instruction"], 1)
        return OK

    def action(self) -> int:
        if self._registered is None:
            return INSTRUCTION_ERROR
        address, data = self._registered
        self._registered = None
        self._put(REGISTERS["registered_instruction"], 0)
        return self.write(address, data)

    def reboot(self) -> None:
        """RAM back to defaults, hardware error cleared, multi-turn count dropped; EEPROM kept."""
        for register in XM430_W350:
            if not register.eeprom:
                self._put(register, register.default)
        self._reset_indirect_addresses()
        self._registered = None
        self._drop_turns()
        # After boot the goal is where the shaft is, so enabling torque holds still (UNVERIFIED for modes 3-5).
        self._put(REGISTERS["goal_position"], self.value("present_position"))

    def clear_multi_turn(self, params: bytes) -> int:
        """The Clear instruction: drop the multi-turn count, refused while the shaft moves."""
        if params != _CLEAR_MULTI_TURN:
            return INSTRUCTION_ERROR
        if self.value("moving"):
            return RESULT_FAIL
        self._drop_turns()
        return OK

    def factory_reset(self, option: int) -> int:
        """Option 0x01 keeps the ID, 0x02 the ID and baud rate; 0xFF (reset the ID too) is not emulated."""
        if option not in (0x01, 0x02):
            return RESULT_FAIL if option == 0xFF else INSTRUCTION_ERROR
        keep = {"id", "model_number", "firmware_version"} | ({"baud_rate"} if option == 0x02 else set())
        for register in XM430_W350:
            if register.name not in keep:
                self._put(register, register.default)
        self._reset_indirect_addresses()
        return OK

    # --- faults and the watchdog ---------------------------------------------------------------------------

    def set_hardware_error(self, bits: int) -> None:
        """Register 70 := ``bits``; a non-zero value drops torque, as the Shutdown bits do on the real motor."""
        self._put(REGISTERS["hardware_error_status"], bits)
        if bits:
            self._put(REGISTERS["torque_enable"], 0)

    def watchdog_deadline_s(self, last_instruction_s: float) -> float | None:
        """When the Bus Watchdog trips if no instruction packet arrives first; None while it is inactive."""
        setting = self.value("bus_watchdog")
        if setting <= 0 or not self.value("torque_enable"):
            return None
        return last_instruction_s + setting * BUS_WATCHDOG_UNIT_S

    def trip_watchdog(self) -> None:
        """Stop, and lock the goal registers until Bus Watchdog is written 0.

        The e-Manual says the motor stops; it does not say what the goal registers then read. Here the goal
        that keeps it stopped is written (0 velocity, 0 current, present position): UNVERIFIED.
        """
        self._put(REGISTERS["bus_watchdog"], _WATCHDOG_TRIPPED)
        self._put(REGISTERS["goal_velocity"], 0)
        self._put(REGISTERS["goal_current"], 0)
        self._put(REGISTERS["goal_pwm"], 0)
        self._put(REGISTERS["goal_position"], self.value("present_position"))

    # --- physics -------------------------------------------------------------------------------------------

    def command(self) -> MotorCommand:
        sign = self._direction()
        goal_position_rad = (self.value("goal_position") - self.value("homing_offset")) * POSITION_UNIT_RAD
        return MotorCommand(
            operating_mode=self.value("operating_mode"),
            torque_enabled=self.value("torque_enable") == 1,
            goal_velocity_rad_s=sign * self.value("goal_velocity") * VELOCITY_UNIT_RAD_S,
            goal_position_rad=sign * (goal_position_rad - self._turn_offset_rad),
            goal_current_a=sign * self.value("goal_current") * CURRENT_UNIT_A,
            velocity_limit_rad_s=self.value("velocity_limit") * VELOCITY_UNIT_RAD_S,
        )

    def apply_present(self, present: MotorPresent, t_s: float) -> None:
        sign = self._direction()
        self._shaft_position_rad = present.position_rad
        position = round((sign * present.position_rad + self._turn_offset_rad) / POSITION_UNIT_RAD)
        velocity = round(sign * present.velocity_rad_s / VELOCITY_UNIT_RAD_S)
        self._put(REGISTERS["present_position"], position + self.value("homing_offset"))
        self._put(REGISTERS["present_velocity"], velocity)
        self._put(REGISTERS["present_current"], round(sign * present.current_a / CURRENT_UNIT_A))
        self._put(REGISTERS["moving"], int(abs(velocity) > self.value("moving_threshold")))
        self._put(REGISTERS["realtime_tick"], int(t_s * 1000.0) % 32768)

    def _direction(self) -> int:
        return -1 if self.value("drive_mode") & 0x01 else 1

    def _drop_turns(self) -> None:
        angle_rad = self._direction() * self._shaft_position_rad + self._turn_offset_rad
        self._turn_offset_rad -= _TURN_RAD * math.floor(angle_rad / _TURN_RAD)
        position = round((angle_rad - _TURN_RAD * math.floor(angle_rad / _TURN_RAD)) / POSITION_UNIT_RAD)
        self._put(REGISTERS["present_position"], position + self.value("homing_offset"))

    # --- the table's layout --------------------------------------------------------------------------------

    def _reset_indirect_addresses(self) -> None:
        for block in INDIRECT_BLOCKS:
            for n in range(block.count):
                slot = block.address_start + 2 * n
                self._table[slot : slot + 2] = (block.data_start + n).to_bytes(2, "little")

    def _target(self, address: int) -> int:
        """The byte an access to ``address`` reaches: indirect data stands for the byte its address names."""
        for block in INDIRECT_BLOCKS:
            n = address - block.data_start
            if 0 <= n < block.count:
                slot = block.address_start + 2 * n
                target = int.from_bytes(self._table[slot : slot + 2], "little")
                return target if 0 <= target < CONTROL_TABLE_SIZE else address
        return address

    @staticmethod
    def _is_indirect_address(address: int) -> bool:
        return any(block.address_start <= address < block.address_start + 2 * block.count for block in INDIRECT_BLOCKS)

    def _check_write(self, candidate: bytearray, written: set[int]) -> int:
        """The error number of a write that would leave the table as ``candidate``, or OK."""
        registers: dict[str, Register] = {}
        for address in written:
            register = register_at(address)
            if register is not None:
                registers[register.name] = register
            elif not self._is_indirect_address(address):
                return ACCESS_ERROR  # reserved address (e-Manual: "has not been defined")
        for register in registers.values():
            if not all(register.address + k in written for k in range(register.size)):
                return DATA_LENGTH_ERROR
        torque_on = self.value("torque_enable") == 1
        for register in registers.values():
            if not register.writable or (register.eeprom and torque_on):
                return ACCESS_ERROR

        def new(name: str) -> int:
            reg = REGISTERS[name]
            return decode_register(reg, candidate, reg.address)

        names = registers.keys()
        watchdog_tripped = self.value("bus_watchdog") == _WATCHDOG_TRIPPED
        for name in names:
            error = self._check_value(name, new, watchdog_tripped)
            if error != OK:
                return error
        return OK

    def _check_value(self, name: str, new: _Lookup, watchdog_tripped: bool) -> int:
        value = new(name)
        if name in _GOAL_REGISTERS and watchdog_tripped:
            return DATA_RANGE_ERROR  # e-Manual, Bus Watchdog: goals are read-only until it is cleared
        if name in ("id", "baud_rate") and value != self.value(name):
            return RESULT_FAIL  # changing the ID or baud rate on the fly is not emulated
        if name == "torque_enable":
            if value not in (0, 1):
                return DATA_RANGE_ERROR
            if value == 1 and self.hardware_error:
                return RESULT_FAIL  # refused until Reboot; the real error number is UNVERIFIED
        if name == "operating_mode" and value not in _OPERATING_MODES:
            return DATA_RANGE_ERROR
        if name == "velocity_limit" and not 0 <= value <= _VELOCITY_LIMIT_MAX:
            return DATA_RANGE_ERROR
        if name == "return_delay_time" and value > _RETURN_DELAY_MAX:
            return DATA_RANGE_ERROR
        if name == "status_return_level" and value > 2:
            return DATA_RANGE_ERROR
        if name == "bus_watchdog" and not (0 <= value <= 127 and (value == 0 or not watchdog_tripped)):
            return DATA_RANGE_ERROR  # while tripped only 0 (clear) is accepted: UNVERIFIED for 1..127
        # Goals beyond their limit registers: "Data Limit Error" per the Protocol 2.0 error table.
        if name == "goal_velocity" and abs(value) > new("velocity_limit"):
            return DATA_LIMIT_ERROR
        if name == "goal_current" and abs(value) > new("current_limit"):
            return DATA_LIMIT_ERROR
        if (
            name == "goal_position"
            and new("operating_mode") == OperatingMode.POSITION
            and not new("min_position_limit") <= value <= new("max_position_limit")
        ):
            return DATA_LIMIT_ERROR
        return OK
