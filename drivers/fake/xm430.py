"""An emulated bus of Dynamixel XM430-W350 motors (Protocol 2.0) on a pseudo-terminal, byte for byte.

A client (dynamixel-sdk, the goatd driver) opens :attr:`path` as if it
were the USB adapter. Every instruction of the e-Manual that the driver can use is answered as the motors
would: Ping (also broadcast), Read, Write, Reg Write/Action, Reboot, Clear, Factory Reset (options 1 and 2),
Sync Read, Fast Sync Read, Sync Write, Bulk Read, Fast Bulk Read and Bulk Write. Replies honour each motor's
Return Delay Time and Status Return Level and are paced at the baud rate.

Choices where the e-Manual gives no answer:

* Reception follows the e-Manual's order: find the header (FF FF FD FD is stuffed data, not one), take LEN bytes,
  check the CRC over them as received, then remove the byte stuffing. The e-Manual does not say what firmware
  does with an FF FF FD inside a packet that is not followed by the stuffing FD (a sender that did not stuff, as
  dynamixel-sdk 4.1 does not). The emulator removes the byte after it whatever it is, the stricter reading
  (UNVERIFIED on a real motor): such a Write is one byte short (Data Length Error), and a Sync Write cannot be
  split into its motors' shares and is ignored.
* A received packet whose CRC fails is dropped without a reply. The e-Manual's reception order only goes on
  once the CRC matches, and a corrupt packet's ID cannot be trusted to pick the motor that would answer.
* A Fast Sync/Bulk Read reply from which some requested motors are missing (silent, or firmware < 45) still
  announces every requested motor in LEN, so the client sees a short packet: RX_CORRUPT after its timeout.
* Any valid instruction packet on the bus, whichever ID it is for, feeds every motor's Bus Watchdog.
* A delayed reply holds the whole bus (it is half-duplex: nothing else is answered meanwhile).
* A request already followed by another instruction when the emulator gets to it is carried out but not
  answered: the host only transmits again once it has given up on the reply, so a real motor's answer would
  have come long before, and a late one would be taken for the answer to the newer request. This happens only
  when the serving thread itself ran late (it shares the CPU, and the GIL if in-process, with the client).
* The Bus Watchdog judges a silence by what the serving thread heard: a packet found after the thread was held
  up counts as having arrived as early as it may have, so that the emulator's own lateness never trips it.
* Changing the ID or the baud rate, and Factory Reset option 0xFF, are refused with Result Fail.
"""

from __future__ import annotations

import fcntl
import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

from drivers.dynamixel import protocol
from drivers.dynamixel.control_table import (
    BROADCAST_ID,
    FAST_SYNC_READ_MIN_FIRMWARE,
    MAX_ID,
    REGISTERS,
    XM430_W350_MODEL,
    Instruction,
    encode_register,
)
from drivers.dynamixel.protocol import FastReplyEntry, Packet, PacketParser
from drivers.errors import FrameError, PortError
from drivers.fake.device import EmulatedDevice
from drivers.fake.faults import FaultInjector, InstructionCounter
from drivers.fake.motor_plant import FirstOrderPlant, MotorPlant
from drivers.fake.pty import PtyPort
from drivers.fake.xm430_motor import INSTRUCTION_ERROR, OK, FakeXM430

_log = logging.getLogger(__name__)

DEFAULT_IDS: Final = (11, 12, 13, 14, 21, 22)
_POLL_S: Final = 0.010
"""Longest the serving thread blocks on the port: bounds how late stop() and a watchdog trip are noticed."""
_ACTIVE_CLIENT_S: Final = 1.0
"""While instructions arrived this recently, the plant is kept current between packets (see :meth:`_serve`)."""
_JOIN_TIMEOUT_S: Final = 2.0

_STRAY_PING_DATA: Final = encode_register(REGISTERS["model_number"], XM430_W350_MODEL) + bytes((46,))
"""What a stray packet carries: an XM430-W350's answer to a ping (model number, firmware version)."""

# Status Return Level (register 68): 0 answers Ping only, 1 also reads, 2 everything.
_READS: Final = frozenset(
    {
        Instruction.READ,
        Instruction.SYNC_READ,
        Instruction.FAST_SYNC_READ,
        Instruction.BULK_READ,
        Instruction.FAST_BULK_READ,
    }
)


_GOAL_QUIET: Final = _READS | {Instruction.PING}
"""Instructions that never change a goal: no need to look for one that did."""


@dataclass(frozen=True, slots=True)
class _Reply:
    delay_s: float
    """Wait before sending: the motor's Return Delay Time plus any injected delay."""
    frame: bytes


class FakeXM430Bus(EmulatedDevice):
    """A chain of XM430-W350 motors behind one pseudo-terminal, served on a daemon thread.

    Thread-safety: one lock guards the motors and the plant; the serving thread holds it while it works out a
    reply (not while it waits out return delays or writes to the port), and :meth:`register`,
    :meth:`set_register`, :meth:`set_firmware` and :attr:`faults` take it too, so tests and the bench may call
    them from any thread.
    """

    def __init__(
        self,
        ids: Sequence[int] = DEFAULT_IDS,
        *,
        baudrate: int = 1_000_000,
        plant: MotorPlant | None = None,
        model_number: int = XM430_W350_MODEL,
        firmware_version: int = 46,
    ) -> None:
        if len(set(ids)) != len(ids) or not all(0 <= i <= MAX_ID for i in ids):
            raise ValueError(f"motor IDs must be distinct and within 0..{MAX_ID}: {list(ids)}")
        self._motors = {
            i: FakeXM430(i, model_number=model_number, firmware_version=firmware_version) for i in sorted(ids)
        }
        self._plant = plant if plant is not None else FirstOrderPlant()
        self._lock = threading.Lock()
        self._port = PtyPort(baudrate)
        # Non-blocking, so that a client that stops reading cannot wedge the serving thread inside write().
        flags = fcntl.fcntl(self._port.fileno(), fcntl.F_GETFL)
        fcntl.fcntl(self._port.fileno(), fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self.path: str = self._port.path
        self.faults = FaultInjector(self._inject_hardware_error, self.stop)
        self.counts = InstructionCounter()
        self._parser = PacketParser()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_instruction_s = time.monotonic()
        self._goal_since_s = dict.fromkeys(self._motors, self._last_instruction_s)
        """Per motor, when its Goal Velocity last changed value (monotonic s): the packet's arrival, or the Bus
        Watchdog's trip. Lets a bench time a stop to the packet rather than to its own polling."""
        self._handlers: dict[int, Callable[[Packet], list[_Reply]]] = {
            Instruction.PING: self._ping,
            Instruction.READ: self._read,
            Instruction.WRITE: self._write,
            Instruction.REG_WRITE: self._reg_write,
            Instruction.ACTION: self._action,
            Instruction.FACTORY_RESET: self._factory_reset,
            Instruction.REBOOT: self._reboot,
            Instruction.CLEAR: self._clear,
            Instruction.SYNC_READ: self._sync_read,
            Instruction.FAST_SYNC_READ: self._fast_sync_read,
            Instruction.SYNC_WRITE: self._sync_write,
            Instruction.BULK_READ: self._bulk_read,
            Instruction.FAST_BULK_READ: self._fast_bulk_read,
            Instruction.BULK_WRITE: self._bulk_write,
        }

    # --- lifecycle -----------------------------------------------------------------------------------------

    def start(self) -> None:
        """Serve the port on a daemon thread."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._serve, name=f"fake-xm430 {self.path}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal. Idempotent; waits at most a couple of seconds."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(_JOIN_TIMEOUT_S)
            if thread.is_alive():
                _log.warning("%s: serving thread did not stop within %.1f s", self.path, _JOIN_TIMEOUT_S)
        self._port.close()

    # --- backdoor ------------------------------------------------------------------------------------------

    def register(self, motor_id: int, name: str) -> int:
        """A register's current value (signed registers decoded as signed), physics brought up to now."""
        with self._lock:
            self._advance(time.monotonic())
            return self._motor(motor_id).value(name)

    def goal_velocity_since_s(self, motor_id: int) -> float:
        """When the motor's Goal Velocity last changed value (monotonic s, the clock every process shares)."""
        with self._lock:
            self._motor(motor_id)
            return self._goal_since_s[motor_id]

    def set_register(self, motor_id: int, name: str, value: int) -> None:
        """Store a register value, bypassing every access rule."""
        with self._lock:
            self._advance(time.monotonic())
            self._motor(motor_id).set_value(name, value)

    def set_firmware(self, motor_id: int, version: int) -> None:
        """Change the firmware version a motor reports; below 45 it ignores Fast Sync Read."""
        self.set_register(motor_id, "firmware_version", version)

    def _motor(self, motor_id: int) -> FakeXM430:
        try:
            return self._motors[motor_id]
        except KeyError:
            raise KeyError(f"no emulated motor with ID {motor_id} (IDs: {list(self._motors)})") from None

    def _inject_hardware_error(self, motor_id: int, bits: int) -> None:
        with self._lock:
            self._advance(time.monotonic())
            self._motor(motor_id).set_hardware_error(bits)

    # --- serving -------------------------------------------------------------------------------------------

    def _serve(self) -> None:
        # When the thread last had everything that had reached the port: bytes found later arrived after it.
        drained_s = time.monotonic()
        while not self._stop.is_set():
            try:
                data = self._port.read(_POLL_S)
            except (PortError, OSError):
                break  # the pty was closed: stop() or faults.disconnect()
            heard_s, arrived_after_s = time.monotonic(), drained_s
            drained_s = heard_s
            if data:
                items = self._parser.feed(data)
            elif self._parser.pending:
                items = self._parser.expire()
            else:
                with self._lock:
                    # The line was quiet until heard_s. While a client is polling, also bring the plant up to
                    # now: otherwise the next request would wait for the physics of the whole gap before it is
                    # answered (at 20 Hz, 50 substeps per motor), eating into the client's few-ms deadline.
                    active = heard_s - self._last_instruction_s < _ACTIVE_CLIENT_S
                    self._advance(heard_s, physics=active)
                continue
            instructions = [i for i, item in enumerate(items) if isinstance(item, Packet) and not item.is_status]
            for index, item in enumerate(items):
                superseded = bool(instructions) and index < instructions[-1]
                if not self._serve_one(item, arrived_after_s, heard_s, answer=not superseded):
                    return

    def _serve_one(self, item: Packet | FrameError, arrived_after_s: float, heard_s: float, *, answer: bool) -> bool:
        """Handle one decoded item, which reached the port between the two times; False once the port is gone.

        ``answer`` False: carry the instruction out but send nothing (a later instruction already followed it).
        """
        if isinstance(item, FrameError):
            self.counts.add_frame_error()
            _log.debug("%s: ignored a bad frame: %s", self.path, item)
            return True
        if item.is_status:
            return True  # another device's reply (or our own echo): not for the motors
        try:
            replies = self._handle(item, arrived_after_s, heard_s)
        except Exception:
            # One packet that trips a bug must not take the whole bus down with it.
            _log.exception("%s: failed to handle %s", self.path, item)
            return True
        if not answer:
            if replies:
                self.counts.add_superseded()
                _log.debug("%s: not answering %s: the client has already sent another instruction", self.path, item)
            return True
        return self._send(replies)

    def _send(self, replies: list[_Reply]) -> bool:
        if replies and not self._send_strays():
            return False
        for reply in replies:
            if self._stop.wait(reply.delay_s):
                return False
            try:
                self._port.write(reply.frame)
            except (PortError, OSError):
                return False
        return True

    def _send_strays(self) -> bool:
        """Send the injected stray packets at once, unpaced: they stand for bytes already queued in the adapter."""
        strays = self.faults.take_strays()
        if not strays:
            return True
        data = b"".join(protocol.build_status(from_id, OK, _STRAY_PING_DATA) * count for from_id, count in strays)
        baudrate, self._port.baudrate = self._port.baudrate, None
        try:
            self._port.write(data)
        except (PortError, OSError):
            return False
        finally:
            self._port.baudrate = baudrate
        return True

    def _handle(self, packet: Packet, arrived_after_s: float, heard_s: float) -> list[_Reply]:
        self.counts.add(packet.instruction)
        with self._lock:
            # Watchdogs are judged at the earliest the packet can have arrived: if this thread was held up, the
            # client's packet may have been waiting well before heard_s. It then feeds them from heard_s on (the
            # latest it can have arrived), so a thread that was late never makes the next deadline early.
            self._advance(arrived_after_s, physics=False)
            self._last_instruction_s = max(self._last_instruction_s, heard_s)
            # Physics runs up to this packet under the old commands, then the packet counts.
            self._advance(time.monotonic())
            handler = self._handlers.get(packet.instruction)
            if handler is None:
                return self._unicast_error(packet, INSTRUCTION_ERROR)
            if packet.instruction in _GOAL_QUIET:
                return handler(packet)
            before = self._goal_velocities()
            replies = handler(packet)
            for motor_id, goal in self._goal_velocities().items():
                if goal != before[motor_id]:
                    self._goal_since_s[motor_id] = heard_s
            return replies

    def _goal_velocities(self) -> dict[int, int]:
        return {motor_id: motor.value("goal_velocity") for motor_id, motor in self._motors.items()}

    def _advance(self, now_s: float, *, physics: bool = True) -> None:
        """Trip the watchdogs due by ``now_s`` (each at its own deadline), then bring physics up to now."""
        while True:
            due = [
                (deadline, motor_id)
                for motor_id, motor in self._motors.items()
                if (deadline := motor.watchdog_deadline_s(self._last_instruction_s)) is not None and deadline <= now_s
            ]
            if not due:
                break
            deadline, motor_id = min(due)
            self._step_plant(deadline)
            if self._motors[motor_id].value("goal_velocity"):
                self._goal_since_s[motor_id] = deadline
            self._motors[motor_id].trip_watchdog()
            _log.info("%s: motor %d: bus watchdog tripped", self.path, motor_id)
        if physics:
            self._step_plant(now_s)

    def _step_plant(self, t_s: float) -> None:
        commands = {motor_id: motor.command() for motor_id, motor in self._motors.items()}
        for motor_id, present in self._plant.step(t_s, commands).items():
            if motor_id in self._motors:
                self._motors[motor_id].apply_present(present, t_s)

    # --- replies -------------------------------------------------------------------------------------------

    def _answers(self, motor: FakeXM430, instruction: int) -> bool:
        """Whether the motor sends a status packet for this instruction (Status Return Level, silence)."""
        if self.faults.is_silent(motor.motor_id):
            return False
        if instruction == Instruction.PING:
            return True
        return motor.status_return_level >= (1 if instruction in _READS else 2)

    def _status(self, motor: FakeXM430, instruction: int, error: int, data: bytes = b"") -> list[_Reply]:
        if not self._answers(motor, instruction):
            return []
        frame = protocol.build_status(motor.motor_id, motor.error_byte(error), data)
        if self.faults.take_corruption(motor.motor_id):
            frame = protocol.corrupt_crc(frame)
        return [_Reply(motor.return_delay_s + self.faults.extra_delay_s(motor.motor_id), frame)]

    def _unicast_error(self, packet: Packet, error: int) -> list[_Reply]:
        motor = self._motors.get(packet.packet_id)
        return [] if motor is None else self._status(motor, packet.instruction, error)

    def _targets(self, packet: Packet) -> list[FakeXM430]:
        if packet.packet_id == BROADCAST_ID:
            return list(self._motors.values())
        motor = self._motors.get(packet.packet_id)
        return [] if motor is None else [motor]

    def _ping(self, packet: Packet) -> list[_Reply]:
        replies: list[_Reply] = []
        # Broadcast: every motor answers, in ID order, each after its own return delay.
        for motor in self._targets(packet):
            info = encode_register(REGISTERS["model_number"], motor.model_number)
            info += encode_register(REGISTERS["firmware_version"], motor.firmware_version)
            replies += self._status(motor, packet.instruction, OK, info)
        return replies

    def _read(self, packet: Packet) -> list[_Reply]:
        if len(packet.params) != 4:
            return self._unicast_error(packet, INSTRUCTION_ERROR)
        motor = self._motors.get(packet.packet_id)
        if motor is None:
            return []  # absent, or broadcast: no status for a broadcast Read
        address, length = _u16(packet.params, 0), _u16(packet.params, 2)
        result = motor.read(address, length)
        return self._status(motor, packet.instruction, result.error, result.data)

    def _write(self, packet: Packet) -> list[_Reply]:
        return self._apply_to_targets(packet, lambda motor, address, data: motor.write(address, data))

    def _reg_write(self, packet: Packet) -> list[_Reply]:
        return self._apply_to_targets(packet, lambda motor, address, data: motor.reg_write(address, data))

    def _apply_to_targets(self, packet: Packet, apply: Callable[[FakeXM430, int, bytes], int]) -> list[_Reply]:
        if len(packet.params) < 3:
            return self._unicast_error(packet, INSTRUCTION_ERROR)
        address, data = _u16(packet.params, 0), packet.params[2:]
        replies: list[_Reply] = []
        for motor in self._targets(packet):
            error = apply(motor, address, data)
            if packet.packet_id != BROADCAST_ID:
                replies += self._status(motor, packet.instruction, error)
        return replies

    def _action(self, packet: Packet) -> list[_Reply]:
        replies: list[_Reply] = []
        for motor in self._targets(packet):
            error = motor.action()
            if packet.packet_id != BROADCAST_ID:
                replies += self._status(motor, packet.instruction, error)
        return replies

    def _reboot(self, packet: Packet) -> list[_Reply]:
        replies: list[_Reply] = []
        for motor in self._targets(packet):
            # The motor acknowledges, then reboots; the acknowledgement still carries its alert bit.
            if packet.packet_id != BROADCAST_ID:
                replies += self._status(motor, packet.instruction, OK)
            motor.reboot()
        return replies

    def _clear(self, packet: Packet) -> list[_Reply]:
        replies: list[_Reply] = []
        for motor in self._targets(packet):
            error = motor.clear_multi_turn(packet.params)
            if packet.packet_id != BROADCAST_ID:
                replies += self._status(motor, packet.instruction, error)
        return replies

    def _factory_reset(self, packet: Packet) -> list[_Reply]:
        if len(packet.params) != 1:
            return self._unicast_error(packet, INSTRUCTION_ERROR)
        option = packet.params[0]
        if packet.packet_id == BROADCAST_ID and option == 0xFF:
            return []  # e-Manual: ignored, so that a broadcast cannot give every motor ID 1
        motor = self._motors.get(packet.packet_id)
        if motor is None:
            for each in self._targets(packet):
                each.factory_reset(option)
            return []
        return self._status(motor, packet.instruction, motor.factory_reset(option))

    def _sync_read(self, packet: Packet) -> list[_Reply]:
        request = _parse_sync_read(packet)
        if request is None:
            return []
        address, length, ids = request
        replies: list[_Reply] = []
        # Each motor answers with its own status packet, in the order of the request.
        for motor_id in ids:
            motor = self._motors.get(motor_id)
            if motor is not None:
                result = motor.read(address, length)
                replies += self._status(motor, packet.instruction, result.error, result.data)
        return replies

    def _fast_sync_read(self, packet: Packet) -> list[_Reply]:
        request = _parse_sync_read(packet)
        if request is None:
            return []
        address, length, ids = request
        return self._fast_reply(packet.instruction, [(motor_id, address, length) for motor_id in ids])

    def _bulk_read(self, packet: Packet) -> list[_Reply]:
        request = _parse_bulk_read(packet)
        replies: list[_Reply] = []
        for motor_id, address, length in request or []:
            motor = self._motors.get(motor_id)
            if motor is not None:
                result = motor.read(address, length)
                replies += self._status(motor, packet.instruction, result.error, result.data)
        return replies

    def _fast_bulk_read(self, packet: Packet) -> list[_Reply]:
        request = _parse_bulk_read(packet)
        return [] if request is None else self._fast_reply(packet.instruction, request)

    def _fast_reply(self, instruction: int, request: list[tuple[int, int, int]]) -> list[_Reply]:
        """One packet carrying every answering motor's data, in the order of the request."""
        entries: list[FastReplyEntry] = []
        first_delay_s: float | None = None
        extra_delay_s = 0.0
        corrupt = False
        for motor_id, address, length in request:
            motor = self._motors.get(motor_id)
            if (
                motor is None
                or motor.firmware_version < FAST_SYNC_READ_MIN_FIRMWARE
                or not self._answers(motor, instruction)
            ):
                continue
            result = motor.read(address, length)
            data = result.data if result.error == OK else bytes(length)
            entries.append(FastReplyEntry(motor_id, motor.error_byte(result.error), data))
            # The first motor's return delay opens the packet; the others append without one of their own.
            first_delay_s = motor.return_delay_s if first_delay_s is None else first_delay_s
            extra_delay_s = max(extra_delay_s, self.faults.extra_delay_s(motor_id))
            corrupt = self.faults.take_corruption(motor_id) or corrupt
        if first_delay_s is None:
            return []
        announced = 1 + sum(length + 4 for _, _, length in request)
        frame = protocol.build_fast_read_reply(entries, announced)
        return [_Reply(first_delay_s + extra_delay_s, protocol.corrupt_crc(frame) if corrupt else frame)]

    def _sync_write(self, packet: Packet) -> list[_Reply]:
        params = packet.params
        if packet.packet_id != BROADCAST_ID or len(params) < 4:
            return []
        address, length = _u16(params, 0), _u16(params, 2)
        stride = 1 + length
        if length == 0 or (len(params) - 4) % stride:
            return []  # malformed: no motor can tell which bytes are its own
        for offset in range(4, len(params), stride):
            motor = self._motors.get(params[offset])
            if motor is not None:
                motor.write(address, params[offset + 1 : offset + stride])
        return []

    def _bulk_write(self, packet: Packet) -> list[_Reply]:
        params = packet.params
        if packet.packet_id != BROADCAST_ID:
            return []
        offset = 0
        while offset + 5 <= len(params):
            motor_id, address, length = params[offset], _u16(params, offset + 1), _u16(params, offset + 3)
            data = params[offset + 5 : offset + 5 + length]
            if length == 0 or len(data) != length:
                break
            motor = self._motors.get(motor_id)
            if motor is not None:
                motor.write(address, data)
            offset += 5 + length
        return []


def _u16(data: bytes, offset: int) -> int:
    return data[offset] | data[offset + 1] << 8


def _parse_sync_read(packet: Packet) -> tuple[int, int, list[int]] | None:
    params = packet.params
    if packet.packet_id != BROADCAST_ID or len(params) < 5:
        return None
    return _u16(params, 0), _u16(params, 2), list(params[4:])


def _parse_bulk_read(packet: Packet) -> list[tuple[int, int, int]] | None:
    params = packet.params
    if packet.packet_id != BROADCAST_ID or not params or len(params) % 5:
        return None
    return [(params[i], _u16(params, i + 1), _u16(params, i + 3)) for i in range(0, len(params), 5)]
