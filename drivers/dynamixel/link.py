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

from drivers.dynamixel.control_table import (
    BROADCAST_ID,
    Register,
    decode_register,
    encode_register,
    status_error_name,
)
from drivers.dynamixel.counters import BusCounters
from drivers.dynamixel.port import DEFAULT_MARGIN_S, LowLatencyPortHandler, reply_timeout_s
from drivers.dynamixel.protocol import (
    FAST_REPLY_HEAD,
    FAST_SEGMENT_OVERHEAD,
    INSTRUCTION_PACKET_OVERHEAD,
    STATUS_ERROR_INDEX,
    STATUS_ID_INDEX,
    STATUS_LENGTH_INDEX,
    STATUS_LENGTH_OVERHEAD,
    STATUS_PACKET_OVERHEAD,
    STATUS_PARAMS_INDEX,
    FastReplyDefect,
    Reply,
    parse_fast_sync_reply,
)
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

_MAX_DISCARD_S = 0.020
"""Longest wait for a quiet line after a failed transaction (a babbling bus must not stall the tick); at least
three quiet periods where those are long (a 16 ms latency timer)."""
_DISCARD_CHUNK = 1024
_PING_DATA_SIZE = 3
"""A ping's status packet carries the model number (2 bytes) and the firmware version."""
_READ_PARAMS = 4
"""Start address and data length (2 bytes each): a Read's parameters, and what precedes a Sync Read's IDs."""
SYNC_READ_ADDRESS = 0
SYNC_READ_SIZES = (11, 12, 13, 14)
"""The resynchronising read after a lost reply (:meth:`MotorLink._resynchronise`): the control table from address
0 (model number up to the protocol type, all defined on an XM430) in lengths no other request of goatd's uses
(replies of 1, 2, 3 or 4 bytes, and 10 for the present-state block), taken in turn so that one resynchronising
read is not taken for the one before it either."""


class SyncWriter:
    """A Sync Write of one register to a fixed set of motors, reusing one SDK group (``changeParam``)."""

    def __init__(self, link: MotorLink, register: Register, motor_ids: Sequence[int]) -> None:
        self._link = link
        self._register = register
        self.motor_ids = tuple(motor_ids)
        self._group = GroupSyncWrite(link.port, link.packet_handler, register.address, register.size)
        for motor_id in self.motor_ids:
            self._group.addParam(motor_id, encode_register(register, 0))

    def write(self, values: Sequence[int]) -> None:
        """Send one value per motor (motor units) in one packet; motors send no reply."""
        if len(values) != len(self.motor_ids):
            raise ValueError(f"{self._register.name}: {len(values)} values for {len(self.motor_ids)} motors")
        for motor_id, value in zip(self.motor_ids, values, strict=True):
            self._group.changeParam(motor_id, encode_register(self._register, value))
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
        self._suspect: set[int] = set()
        """Motors whose reply to a failed request may still come: resynchronised before their next transaction."""
        self._sync_reads = 0
        self._latency_timer_s = latency_timer_s
        self._reply_margin_s = reply_margin_s
        self.last_sent_s: dict[int, float] = {}
        """``time.monotonic()`` when an instruction packet addressed to each motor (by its ID, or in a group's ID
        list) last went out: what a motor's Bus Watchdog counts from, if it counts per motor (UNVERIFIED)."""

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
        expected_length = register.size + STATUS_LENGTH_OVERHEAD
        with self.transaction(motor_id, what):
            self.check(ph.readTx(self.port, motor_id, register.address, register.size), motor_id, what)
            while True:
                rx, result = ph.rxPacket(self.port, False)
                self.check(result, motor_id, what)
                # Protocol 2.0 has no sequence numbers: a late reply to an earlier request (a ping, another
                # read) from the same motor is told apart only by its length, another motor's by its ID.
                length = rx[STATUS_LENGTH_INDEX] | rx[STATUS_LENGTH_INDEX + 1] << 8
                if rx[STATUS_ID_INDEX] == motor_id and length == expected_length:
                    break
                self._stray(rx, what)
                # rxPacket checks the deadline only while a packet is incomplete: a stream of whole stray packets
                # would keep this loop going for as long as it lasts.
                if self.port.isPacketTimeout():
                    raise MotorNoReply(motor_id, f"no status packet to {what} (only stray packets until the deadline)")
            self.check(result, motor_id, what, rx[STATUS_ERROR_INDEX])
            return decode_register(register, rx, STATUS_PARAMS_INDEX)

    def write(self, motor_id: int, register: Register, value: int) -> None:
        """Write one register and wait for the motor's acknowledgement."""
        what = f"write {register.name}={value}"
        with self.transaction(motor_id, what):
            result, error = self.packet_handler.writeTxRx(
                self.port, motor_id, register.address, register.size, encode_register(register, value)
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
            while True:
                rx, result = ph.rxPacket(self.port, True)
                # A unicast status packet (a late reply to an earlier request) is no part of this reply, whether
                # its CRC holds or not: drop it and wait on for the broadcast one, but not past the deadline.
                if result == COMM_RX_TIMEOUT or len(rx) <= STATUS_ID_INDEX or rx[STATUS_ID_INDEX] == BROADCAST_ID:
                    break
                self._stray(rx, "Fast Sync Read")
                if self.port.isPacketTimeout():
                    rx, result = [], COMM_RX_TIMEOUT
                    break
            # A good packet CRC vouches for every segment; only a rejected reply needs each segment checked.
            replies, defect = parse_fast_sync_reply(rx, ids, size, check_segment_crcs=result != COMM_SUCCESS)
            if defect is None and result == COMM_SUCCESS:
                return replies
            if defect is None:  # every segment checks out, so only the packet's tail is damaged
                defect = FastReplyDefect(len(ids) - 1, False, "packet CRC mismatch")
            culprit = ids[defect.index]
            message = f"Fast Sync Read: {defect.reason} ({len(replies)} of {len(ids)} motors received)"
            raise MotorNoReply(culprit, message) if defect.missing else MotorCorruptReply(culprit, message)

    def sync_read(self, motor_ids: Sequence[int], address: int, size: int) -> dict[int, Reply]:
        """Sync Read: one request, one status packet per motor; names every motor whose packet failed.

        Each packet is matched to its motor by ID, in whatever order they come: the SDK's per-motor ``readRx``
        would throw away the packets of the motors after a silent one while it waits for it.
        """
        ph, ids = self.packet_handler, list(motor_ids)
        replies: dict[int, Reply] = {}
        corrupt: list[int] = []
        expected_length = size + STATUS_LENGTH_OVERHEAD
        with self.transaction(ids, "Sync Read"):
            result = ph.syncReadTx(self.port, address, size, ids, len(ids), False)
            self.check(result, ids, "Sync Read request")
            pending = set(ids)
            while pending:
                rx, result = ph.rxPacket(self.port, False)
                if result == COMM_RX_TIMEOUT or len(rx) <= STATUS_LENGTH_INDEX + 1:
                    break
                motor_id = rx[STATUS_ID_INDEX]
                length = rx[STATUS_LENGTH_INDEX] | rx[STATUS_LENGTH_INDEX + 1] << 8
                if motor_id in pending and length == expected_length:
                    pending.discard(motor_id)
                    if result == COMM_SUCCESS:
                        replies[motor_id] = Reply(rx[STATUS_ERROR_INDEX], bytes(rx[STATUS_PARAMS_INDEX:][:size]))
                    else:
                        corrupt.append(motor_id)
                else:
                    if result == COMM_SUCCESS:
                        self._stray(rx, "Sync Read")
                    if self.port.isPacketTimeout():
                        break  # only stray packets until the deadline (see read())
            silent = [i for i in ids if i in pending]
            if silent:
                raise MotorNoReply(silent, f"no status packet to Sync Read ({len(replies)} answered)")
            if corrupt:
                raise MotorCorruptReply(corrupt, "incorrect status packet to Sync Read")
        return replies

    def sync_writer(self, register: Register, motor_ids: Sequence[int]) -> SyncWriter:
        return SyncWriter(self, register, motor_ids)

    # --- costs ----------------------------------------------------------------------------------------------

    def single_timeout_s(self) -> float:
        """How long a ping or a small read of a silent motor takes to fail, including the resynchronisation a
        previous failure has left pending (see :meth:`resync_cost_s`)."""
        request = INSTRUCTION_PACKET_OVERHEAD + _READ_PARAMS
        return self.resync_cost_s() + self._reply_timeout_s(request, STATUS_PACKET_OVERHEAD + _PING_DATA_SIZE)

    def group_read_timeout_s(self, n_motors: int, size: int, *, fast: bool) -> float:
        """How long a (Fast) Sync Read of ``n_motors`` x ``size`` bytes takes to fail when a motor is silent,
        including any pending resynchronisation."""
        request = INSTRUCTION_PACKET_OVERHEAD + _READ_PARAMS + n_motors
        reply = (
            FAST_REPLY_HEAD + n_motors * (size + FAST_SEGMENT_OVERHEAD)
            if fast
            else n_motors * (STATUS_PACKET_OVERHEAD + size)
        )
        return self.resync_cost_s() + self._reply_timeout_s(request, reply)

    def resync_cost_s(self) -> float:
        """The longest the next transaction may first wait for a quiet line, after a lost or garbled reply (else 0)."""
        return self._max_discard_s if self._reply_may_be_late else 0.0

    def _reply_timeout_s(self, tx_bytes: int, rx_bytes: int) -> float:
        # The deadline LowLatencyPortHandler sets; a different port handler (the benchmark's stock one) has its
        # own, so these are estimates there.
        return reply_timeout_s(tx_bytes, rx_bytes, self.baudrate, self._latency_timer_s, self._reply_margin_s)

    # --- result mapping -------------------------------------------------------------------------------------

    @contextmanager
    def transaction(self, motor_ids: int | Sequence[int], what: str) -> Iterator[None]:
        """Count one instruction packet, translate what the SDK or pyserial throw, and count the failure."""
        self.counters.transactions += 1
        sent_s = time.monotonic()
        for motor_id in (motor_ids,) if isinstance(motor_ids, int) else motor_ids:
            self.last_sent_s[motor_id] = sent_s
        try:
            with self._sdk_guard(motor_ids, what):
                if self._reply_may_be_late:
                    self._discard_late_replies()
                if isinstance(motor_ids, int) and motor_ids in self._suspect:
                    self._resynchronise(motor_ids)
                yield
        except DriverError as exc:
            self.counters.errors[type(exc).__name__] += 1
            if isinstance(exc, MotorNoReply | MotorCorruptReply):
                self._reply_may_be_late = True
                if isinstance(motor_ids, int):
                    # A group's late replies are told apart by their ID or length (no single request matches
                    # them); a single request's are not: the motor's next transaction resynchronises first.
                    self._suspect.add(motor_ids)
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
        self.counters.resyncs += 1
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

    def _resynchronise(self, motor_id: int) -> None:
        """Wait for the reply to a request only this one can have, before the motor's next transaction.

        Protocol 2.0 has no sequence numbers, and the quiet line that :meth:`_discard_late_replies` waits for does not
        prove a late reply is not still on its way (a USB adapter holding it, a motor slowed down). A motor answers in
        order, though: once the reply to a read of a length nothing else asks for has come, every older reply of
        that motor has come before it, and was dropped for its length. So a late one-byte reply can never be taken
        for the next one-byte read (a firmware version read as a hardware error), nor a late acknowledgement for
        the next write's. Costs one short read, only after a failure."""
        size = SYNC_READ_SIZES[self._sync_reads % len(SYNC_READ_SIZES)]
        self._sync_reads += 1
        ph, what = self.packet_handler, f"resynchronising read ({size} bytes)"
        self.check(ph.readTx(self.port, motor_id, SYNC_READ_ADDRESS, size), motor_id, what)
        expected_length = size + STATUS_LENGTH_OVERHEAD
        while True:
            rx, result = ph.rxPacket(self.port, False)
            if result == COMM_RX_TIMEOUT or len(rx) <= STATUS_LENGTH_INDEX + 1:
                raise MotorNoReply(motor_id, f"no status packet to the {what}")
            length = rx[STATUS_LENGTH_INDEX] | rx[STATUS_LENGTH_INDEX + 1] << 8
            if rx[STATUS_ID_INDEX] == motor_id and length == expected_length:
                self.check(result, motor_id, what)
                break
            self._stray(rx, what)
            if self.port.isPacketTimeout():
                raise MotorNoReply(motor_id, f"no status packet to the {what} (only stray packets until the deadline)")
        self._suspect.discard(motor_id)
        self.counters.resyncs += 1

    def _stray(self, rx: Sequence[int], what: str) -> None:
        self.counters.stray_packets += 1
        log.debug("%s: %s: dropped a stray status packet from ID %d", self.port_name, what, rx[STATUS_ID_INDEX])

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
