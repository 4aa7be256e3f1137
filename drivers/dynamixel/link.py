"""Typed Protocol 2.0 transactions on one serial port, built on dynamixel-sdk.

This is the only module that calls the SDK. Each method is one transaction (an instruction packet and its
status packets); it returns decoded values or raises a :mod:`drivers.errors` exception naming the motor(s):
SDK result codes, serial exceptions and the SDK's own crashes on short packets (``IndexError``) never escape.

Group reads go through the packet handler rather than ``GroupSyncRead``, which drops each motor's error byte
(hiding the hardware-alert bit) and discards a partial reply (hiding which motor it stopped at).

Not thread-safe, like the SDK under it: call every method from the one thread that owns the bus.
"""

from __future__ import annotations

import logging
import termios
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import serial
from dynamixel_sdk import (
    COMM_NOT_AVAILABLE,
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    COMM_TX_ERROR,
    COMM_TX_FAIL,
    GroupSyncWrite,
    PacketHandler,
)

from drivers.dynamixel.control_table import BROADCAST_ID, Instruction, Register, status_error_name
from drivers.dynamixel.counters import BusCounters
from drivers.dynamixel.port import DEFAULT_MARGIN_S, LowLatencyPortHandler
from drivers.dynamixel.units import encode
from drivers.errors import (
    DriverError,
    MotorCorruptReply,
    MotorError,
    MotorNoReply,
    MotorStatusError,
    PortError,
)

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 2.0

PortHandlerFactory = Callable[[str], Any]
"""Builds an SDK ``PortHandler`` (or a subclass) for a port path; the benchmark swaps in the stock one."""

# Status packet layout (Protocol 2.0): FF FF FD 00 ID LEN_L LEN_H 55 ERR params CRC_L CRC_H.
_ID = 4
_LENGTH = 5
_INSTRUCTION = 7
_ERROR = 8
_PARAMS = 9
_STATUS_OVERHEAD = 4
"""LEN of a status packet counts the instruction, error and CRC bytes besides its parameters."""
_FAST_FIRST_SEGMENT = 8
_SEGMENT_OVERHEAD = 4
"""Each Fast Sync Read segment carries ERR, ID, data and a 2-byte CRC."""
_MAX_DISCARD_S = 0.020
"""Longest wait for a quiet line after a failed transaction (a babbling bus must not stall the tick); at least
three quiet periods where those are long (a 16 ms latency timer)."""
_DISCARD_CHUNK = 1024


@dataclass(frozen=True, slots=True)
class Reply:
    """One motor's answer to a read: the status packet's error byte and the data bytes."""

    error: int
    data: bytes


@dataclass(frozen=True, slots=True)
class FastReplyDefect:
    """Where a Fast Sync Read reply stops being usable."""

    index: int
    """Position in the requested ID list of the first motor whose segment is missing or damaged."""
    missing: bool
    """True when the segment never arrived, False when it arrived damaged."""
    reason: str


def parse_fast_sync_reply(
    rx: Sequence[int], ids: Sequence[int], size: int, crc: Callable[[int, Sequence[int], int], int] | None
) -> tuple[dict[int, Reply], FastReplyDefect | None]:
    """Split a Fast Sync Read reply into per-motor replies, locating the first bad segment.

    ``crc(accumulator, data, length)`` continues the CRC-16 over ``data``; when given, every segment's running
    CRC is checked (needed only for a reply the SDK rejected: a good packet CRC covers every byte before it).
    """
    replies: dict[int, Reply] = {}
    if len(rx) <= _INSTRUCTION or rx[_ID] != BROADCAST_ID or rx[_INSTRUCTION] != Instruction.STATUS:
        return replies, FastReplyDefect(0, len(rx) == 0, "no Fast Sync Read status packet")
    running_crc, crc_from = 0, 0
    stride = size + _SEGMENT_OVERHEAD
    for index, motor_id in enumerate(ids):
        start = _FAST_FIRST_SEGMENT + index * stride
        crc_at = start + 2 + size
        if crc_at + 2 > len(rx):
            return replies, FastReplyDefect(index, True, f"reply ended before motor {motor_id}'s data")
        if rx[start + 1] != motor_id:
            # A motor that stays silent leaves out its segment: the next one belongs to a later motor.
            skipped = rx[start + 1] in ids[index + 1 :]
            return replies, FastReplyDefect(
                index, skipped, f"no segment from motor {motor_id} (found ID {rx[start + 1]})"
            )
        if crc is not None:
            # The running CRC runs from the first header byte up to each segment's CRC, earlier CRCs included.
            running_crc = crc(running_crc, list(rx[crc_from:crc_at]), crc_at - crc_from)
            crc_from = crc_at
            if running_crc != rx[crc_at] | rx[crc_at + 1] << 8:
                return replies, FastReplyDefect(index, False, f"CRC mismatch in motor {motor_id}'s segment")
        replies[motor_id] = Reply(rx[start], bytes(rx[start + 2 : crc_at]))
    expected_length = _FAST_FIRST_SEGMENT + len(ids) * stride
    if len(rx) != expected_length:
        return replies, FastReplyDefect(len(ids) - 1, False, f"reply is {len(rx)} bytes, expected {expected_length}")
    return replies, None


class SyncWriter:
    """A Sync Write of one register to a fixed set of motors, reusing one SDK group (``changeParam``)."""

    def __init__(self, link: MotorLink, register: Register, motor_ids: Sequence[int]) -> None:
        self._link = link
        self._register = register
        self.motor_ids = tuple(motor_ids)
        self._group = GroupSyncWrite(link.port, link.packet_handler, register.address, register.size)
        for motor_id in self.motor_ids:
            self._group.addParam(motor_id, encode(register, 0))

    def write(self, values: Sequence[int]) -> None:
        """Send one value per motor (motor units) in one packet; motors send no reply."""
        if len(values) != len(self.motor_ids):
            raise ValueError(f"{self._register.name}: {len(values)} values for {len(self.motor_ids)} motors")
        for motor_id, value in zip(self.motor_ids, values, strict=True):
            self._group.changeParam(motor_id, encode(self._register, value))
        what = f"Sync Write {self._register.name}"
        with self._link.transaction(self.motor_ids, what):
            self._link.check(self._group.txPacket(), self.motor_ids, what)


class MotorLink:
    """Protocol 2.0 transactions on one port; every failure is a :mod:`drivers.errors` exception."""

    def __init__(
        self,
        port_name: str,
        baudrate: int,
        *,
        latency_timer_s: float = 0.001,
        reply_margin_s: float = DEFAULT_MARGIN_S,
        port_handler_factory: PortHandlerFactory | None = None,
        counters: BusCounters | None = None,
    ) -> None:
        """``reply_margin_s``: slack on every reply deadline for the host's scheduling jitter (see
        :mod:`drivers.dynamixel.port`); it also sizes the quiet line awaited after a failed transaction."""
        self.port_name = port_name
        self.baudrate = baudrate
        factory = port_handler_factory or (
            lambda path: LowLatencyPortHandler(path, latency_timer_s=latency_timer_s, margin_s=reply_margin_s)
        )
        self.port: Any = factory(port_name)
        self.packet_handler: Any = PacketHandler(PROTOCOL_VERSION)
        self.counters = counters if counters is not None else BusCounters()
        # A reply that missed its deadline may still be on its way; this long without a byte means it is not.
        # Same slack as a reply: a motor whose reply we just gave up on is late by up to that much.
        self._quiet_s = 2.0 * latency_timer_s + reply_margin_s
        self._max_discard_s = max(_MAX_DISCARD_S, 3.0 * self._quiet_s)
        self._reply_may_be_late = False
        self.last_transaction_s = time.monotonic()
        """``time.monotonic()`` when the latest instruction packet went out (the motors' watchdogs count from it)."""

    # --- port -----------------------------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        return bool(self.port.is_open)

    def open(self) -> None:
        try:
            opened = self.port.setBaudRate(self.baudrate)
        except (serial.SerialException, OSError, ValueError) as exc:  # the stock handler does not map these
            raise PortError(f"{self.port_name}: cannot open at {self.baudrate} bit/s: {exc}") from exc
        if not opened:
            raise PortError(f"{self.port_name}: dynamixel-sdk refuses {self.baudrate} bit/s")

    def close(self) -> None:
        """Release the port; never raises (a vanished adapter is logged)."""
        if self.port.ser is None:
            return
        try:
            self.port.closePort()
        except (DriverError, serial.SerialException, OSError) as exc:
            log.warning("%s: error while closing: %s", self.port_name, exc)

    # --- single-motor transactions --------------------------------------------------------------------------

    def ping(self, motor_id: int) -> int:
        """The motor's model number."""
        with self.transaction(motor_id, "ping"):
            model, result, error = self.packet_handler.ping(self.port, motor_id)
            self.check(result, motor_id, "ping", error)
        return int(model)

    def broadcast_ping(self) -> tuple[dict[int, tuple[int, int]], bool]:
        """``{id: (model number, firmware version)}`` of every motor that answered, and whether the replies were
        all intact (False: some were garbled, so a per-ID scan may find more)."""
        with self.transaction((), "broadcast ping"):
            found, result = self.packet_handler.broadcastPing(self.port)
            if result not in (COMM_SUCCESS, COMM_RX_TIMEOUT, COMM_RX_CORRUPT):
                self.check(result, (), "broadcast ping")
        motors = {int(i): (int(v[0]), int(v[1])) for i, v in found.items()}
        return motors, result != COMM_RX_CORRUPT

    def read(self, motor_id: int, register: Register) -> int:
        """One register's value (sign-extended where the control table says so). The alert bit is ignored:
        callers that care read Hardware Error Status, which must stay readable while the alert is up."""
        what = f"read {register.name}"
        ph = self.packet_handler
        with self.transaction(motor_id, what):
            self.check(ph.readTx(self.port, motor_id, register.address, register.size), motor_id, what)
            while True:
                rx, result = ph.rxPacket(self.port, False)
                self.check(result, motor_id, what)
                # Protocol 2.0 has no sequence numbers: a late reply to an earlier request (a ping, another
                # read) from the same motor is told apart only by its length. Skip it; the deadline still holds.
                if rx[_ID] == motor_id and (rx[_LENGTH] | rx[_LENGTH + 1] << 8) == register.size + _STATUS_OVERHEAD:
                    break
            self.check(result, motor_id, what, rx[_ERROR])
            data = rx[_PARAMS : _PARAMS + register.size]
        return int.from_bytes(bytes(data), "little", signed=register.signed)

    def write(self, motor_id: int, register: Register, value: int) -> None:
        """Write one register and wait for the motor's acknowledgement."""
        what = f"write {register.name}={value}"
        with self.transaction(motor_id, what):
            result, error = self.packet_handler.writeTxRx(
                self.port, motor_id, register.address, register.size, encode(register, value)
            )
            self.check(result, motor_id, what, error)

    def reboot(self, motor_id: int) -> None:
        with self.transaction(motor_id, "reboot"):
            result, error = self.packet_handler.reboot(self.port, motor_id)
            self.check(result, motor_id, "reboot", error)

    # --- group transactions ---------------------------------------------------------------------------------

    def fast_sync_read(self, motor_ids: Sequence[int], address: int, size: int) -> dict[int, Reply]:
        """Fast Sync Read (firmware >= 45): one request, one reply packet with a segment per motor."""
        ph, ids = self.packet_handler, list(motor_ids)
        with self.transaction(ids, "Fast Sync Read"):
            result = ph.syncReadTx(self.port, address, size, ids, len(ids), True)
            self.check(result, ids, "Fast Sync Read request")
            rx, result = ph.rxPacket(self.port, True)
            # A good packet CRC vouches for every segment; only a rejected reply needs each segment checked.
            crc = None if result == COMM_SUCCESS else ph.updateCRC
            replies, defect = parse_fast_sync_reply(rx, ids, size, crc)
            if defect is None and result == COMM_SUCCESS:
                return replies
            if defect is None:  # every segment checks out, so only the packet's tail is damaged
                defect = FastReplyDefect(len(ids) - 1, False, "packet CRC mismatch")
            culprit = ids[defect.index]
            message = f"Fast Sync Read: {defect.reason} ({len(replies)} of {len(ids)} motors received)"
            raise MotorNoReply(culprit, message) if defect.missing else MotorCorruptReply(culprit, message)

    def sync_read(self, motor_ids: Sequence[int], address: int, size: int) -> dict[int, Reply]:
        """Sync Read: one request, one status packet per motor; names every motor whose packet failed."""
        ph, ids = self.packet_handler, list(motor_ids)
        replies: dict[int, Reply] = {}
        silent: list[int] = []
        corrupt: list[int] = []
        with self.transaction(ids, "Sync Read"):
            result = ph.syncReadTx(self.port, address, size, ids, len(ids), False)
            self.check(result, ids, "Sync Read request")
            # Keep reading after a failure: later packets may already be buffered, and each one names a motor.
            for motor_id in ids:
                with self._sdk_guard(motor_id, "Sync Read"):
                    data, result, error = ph.readRx(self.port, motor_id, size)
                if result == COMM_RX_TIMEOUT:
                    silent.append(motor_id)
                elif result != COMM_SUCCESS or len(data) != size:
                    corrupt.append(motor_id)
                else:
                    replies[motor_id] = Reply(int(error), bytes(data))
            if silent:
                raise MotorNoReply(silent, f"no status packet to Sync Read ({len(replies)} answered)")
            if corrupt:
                raise MotorCorruptReply(corrupt, "incorrect status packet to Sync Read")
        return replies

    def sync_writer(self, register: Register, motor_ids: Sequence[int]) -> SyncWriter:
        return SyncWriter(self, register, motor_ids)

    # --- result mapping -------------------------------------------------------------------------------------

    @contextmanager
    def transaction(self, motor_ids: int | Sequence[int], what: str) -> Iterator[None]:
        """Count one instruction packet, translate what the SDK or pyserial throw, and count the failure."""
        self.counters.transactions += 1
        self.last_transaction_s = time.monotonic()
        try:
            with self._sdk_guard(motor_ids, what):
                if self._reply_may_be_late:
                    self._discard_late_replies()
                yield
        except DriverError as exc:
            self.counters.errors[type(exc).__name__] += 1
            if isinstance(exc, MotorNoReply | MotorCorruptReply):
                self._reply_may_be_late = True
            raise

    def _discard_late_replies(self) -> None:
        """Resynchronise after a failed transaction: drop what is buffered, then wait for the line to go quiet,
        dropping what arrives meanwhile (bounded), so the next request's reply is the first thing read.

        Protocol 2.0 has no sequence numbers: a late reply to a failed request, landing after the next request
        is sent, would be taken for that request's reply (a firmware version read as a hardware error), and
        every later reply would then be one behind. Done before the next transaction rather than after the
        failure, so that a failing read reports without waiting and a tick with no next transaction pays nothing.
        """
        self._reply_may_be_late = False
        give_up_s = time.monotonic() + self._max_discard_s
        quiet_ms = self._quiet_s * 1000.0
        self.port.clearPort()
        self.port.setPacketTimeoutMillis(quiet_ms)
        dropped = 0
        while not self.port.isPacketTimeout() and time.monotonic() < give_up_s:
            chunk = self.port.readPort(_DISCARD_CHUNK)
            if chunk:
                dropped += len(chunk)
                self.port.setPacketTimeoutMillis(quiet_ms)
        if dropped:
            log.debug("%s: dropped %d late bytes before the next request", self.port_name, dropped)

    @contextmanager
    def _sdk_guard(self, motor_ids: int | Sequence[int], what: str) -> Iterator[None]:
        try:
            yield
        except (serial.SerialException, OSError, termios.error) as exc:
            self.port.is_using = False  # the SDK leaves its busy flag set when I/O throws
            raise PortError(f"{self.port_name}: {what}: {exc}") from exc
        except IndexError as exc:
            # dynamixel-sdk indexes status packets without checking their length.
            self.port.is_using = False
            raise MotorCorruptReply(motor_ids, f"{what}: status packet too short") from exc

    def check(self, result: int, motor_ids: int | Sequence[int], what: str, error: int = 0) -> None:
        """Raise the typed error for an SDK result code, or for a non-zero error number in the status packet."""
        if result == COMM_SUCCESS:
            reason = status_error_name(error)
            if reason is not None and isinstance(motor_ids, int):
                raise MotorStatusError(motor_ids, error, [f"{reason} on {what}"])
            return
        exc: DriverError
        if result == COMM_RX_TIMEOUT:
            exc = MotorNoReply(motor_ids, f"no status packet to {what}")
        elif result == COMM_RX_CORRUPT:
            exc = MotorCorruptReply(motor_ids, f"incorrect status packet to {what}")
        elif result in (COMM_TX_FAIL, COMM_TX_ERROR):
            exc = PortError(f"{self.port_name}: could not send {what}")
        elif result == COMM_PORT_BUSY:
            exc = PortError(f"{self.port_name}: port busy during {what} (bus used from two threads?)")
        elif result == COMM_NOT_AVAILABLE:
            exc = MotorError(motor_ids, f"{what} not available")
        else:
            exc = MotorError(motor_ids, f"{what}: dynamixel-sdk result {result}")
        raise exc
