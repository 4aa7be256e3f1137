"""Dynamixel Protocol 2.0 codec: CRC, byte stuffing, packet builders and an incremental stream parser. No I/O.

Wire format (e-Manual, Protocol 2.0)::

    instruction  FF FF FD 00 | ID | LEN_L LEN_H | INST | params...      | CRC_L CRC_H     LEN = len(params) + 3
    status       FF FF FD 00 | ID | LEN_L LEN_H | 55   | ERR params... | CRC_L CRC_H     LEN = len(params) + 4

LEN counts the stuffed bytes, and the CRC covers the stuffed packet, so a receiver checks the CRC first and
unstuffs afterwards. The fake motor bus speaks through this module; the real driver sends and receives through
dynamixel-sdk's own codec, and uses this module's layout constants and :func:`parse_fast_sync_reply` on what the
SDK hands it. The tests cross-check the two.

dynamixel-sdk 4.1 never stuffs what it sends (``txPacket`` drops ``addStuffing``'s result), so the driver's port
passes every outgoing packet through :func:`stuff_instruction` (drivers.dynamixel.port): a winch goal such as
-131073 (``FF FF FD FF``) then reaches the motor as the e-Manual says it must be sent. A test pins the SDK's
behaviour, so an SDK that starts stuffing by itself is noticed before anything is stuffed twice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from drivers.dynamixel.control_table import BROADCAST_ID, MAX_ID, Instruction
from drivers.errors import FrameError

HEADER: Final = b"\xff\xff\xfd\x00"
_SYNC: Final = b"\xff\xff\xfd"
_STUFF_BYTE: Final = 0xFD
_HEADER_AND_LENGTH: Final = 7
"""FF FF FD 00, ID, LEN_L, LEN_H: the bytes before the ones LEN counts."""
_CRC_SIZE: Final = 2
MIN_INSTRUCTION_LENGTH: Final = 3
"""The smallest LEN: instruction byte and CRC."""
DEFAULT_MAX_LENGTH: Final = 1024
"""Largest LEN the parser accepts; dynamixel-sdk's own packet buffers are this size."""

# Byte positions in a status packet (FF FF FD 00 ID LEN_L LEN_H 55 ERR params CRC_L CRC_H), as received.
STATUS_ID_INDEX: Final = 4
STATUS_LENGTH_INDEX: Final = 5
STATUS_INSTRUCTION_INDEX: Final = 7
STATUS_ERROR_INDEX: Final = 8
STATUS_PARAMS_INDEX: Final = 9
STATUS_LENGTH_OVERHEAD: Final = 4
"""LEN of a status packet counts the instruction, error and CRC bytes besides its parameters."""
INSTRUCTION_PACKET_OVERHEAD: Final = _HEADER_AND_LENGTH + 1 + _CRC_SIZE
"""Bytes of an instruction packet besides its parameters: header, ID, LEN, instruction, CRC."""
STATUS_PACKET_OVERHEAD: Final = INSTRUCTION_PACKET_OVERHEAD + 1
"""Bytes of a status packet besides its data: the same plus the error byte."""
FAST_REPLY_HEAD: Final = _HEADER_AND_LENGTH + 1
"""A fast read reply's bytes before its first segment: header, ID (broadcast), LEN, 0x55."""
FAST_SEGMENT_OVERHEAD: Final = 2 + _CRC_SIZE
"""Each segment of a fast read reply carries ERR, ID, the data and a running CRC."""


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE: Final = _crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, not reflected, no final XOR).

    ``crc`` continues a running CRC, which is how a Fast Sync Read reply chains its per-motor CRCs.
    """
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Insert an extra FD after every FF FF FD in ``payload`` (instruction byte through last parameter)."""
    if _SYNC not in payload:
        return payload
    out = bytearray()
    for i, byte in enumerate(payload):
        out.append(byte)
        if byte == _STUFF_BYTE and i >= 2 and payload[i - 2] == 0xFF and payload[i - 1] == 0xFF:
            out.append(_STUFF_BYTE)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    """Undo :func:`stuff`: drop the FD that follows each FF FF FD."""
    if _SYNC not in payload:
        return payload
    out = bytearray()
    i = 0
    while i < len(payload):
        byte = payload[i]
        out.append(byte)
        if byte == _STUFF_BYTE and i >= 2 and payload[i - 2] == 0xFF and payload[i - 1] == 0xFF:
            # The next byte is the stuffing: skip it, and keep it out of the pattern search.
            i += 1
        i += 1
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Packet:
    """One decoded packet; ``params`` are unstuffed."""

    packet_id: int
    instruction: int
    """An :class:`Instruction` value, or 0x55 for a status packet."""
    params: bytes
    """For a status packet: the error byte followed by the data."""

    @property
    def is_status(self) -> bool:
        return self.instruction == Instruction.STATUS

    @property
    def error(self) -> int:
        """Error byte of a status packet."""
        return self.params[0] if self.is_status and self.params else 0

    @property
    def data(self) -> bytes:
        """Data of a status packet (after the error byte)."""
        return self.params[1:] if self.is_status else self.params


def _frame(packet_id: int, body: bytes) -> bytes:
    """Header, ID, LEN and CRC around an already stuffed ``body`` (instruction through last parameter)."""
    length = len(body) + _CRC_SIZE
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    crc = crc16(body, crc16(head))
    return head + body + crc.to_bytes(2, "little")


def _check_id(packet_id: int) -> None:
    if not (0 <= packet_id <= MAX_ID or packet_id == BROADCAST_ID):
        raise FrameError(f"packet ID {packet_id} is outside 0..{MAX_ID} and is not broadcast")


def build_instruction(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet, stuffed and with its CRC."""
    _check_id(packet_id)
    return _frame(packet_id, stuff(bytes((instruction,)) + params))


def build_status(packet_id: int, error: int, data: bytes = b"") -> bytes:
    """A status packet, stuffed and with its CRC."""
    _check_id(packet_id)
    return _frame(packet_id, stuff(bytes((Instruction.STATUS, error)) + data))


@dataclass(frozen=True, slots=True)
class FastReplyEntry:
    """One motor's share of a Fast Sync Read or Fast Bulk Read reply."""

    motor_id: int
    error: int
    data: bytes


def build_fast_read_reply(entries: Sequence[FastReplyEntry], length: int | None = None) -> bytes:
    """The single reply packet to a Fast Sync Read or Fast Bulk Read.

    ``FF FF FD 00 FE LEN 55 [ERR ID data CRC] x n``: each CRC is the running CRC of every byte from the first FF
    up to it, so the last one is the packet CRC. These packets are not stuffed. ``length`` overrides LEN, for a
    reply that announces more motors than it carries (a participant that stayed silent).
    """
    if not entries:
        raise FrameError("a fast read reply needs at least one motor")
    body_length = sum(len(e.data) + FAST_SEGMENT_OVERHEAD for e in entries)
    declared = 1 + body_length if length is None else length
    out = bytearray(HEADER + bytes((BROADCAST_ID, declared & 0xFF, declared >> 8, Instruction.STATUS)))
    crc = crc16(out)
    for entry in entries:
        _check_id(entry.motor_id)
        segment = bytes((entry.error, entry.motor_id)) + entry.data
        out += segment
        crc = crc16(segment, crc)
        out += crc.to_bytes(2, "little")
        crc = crc16(out[-2:], crc)
    return bytes(out)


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
    rx: Sequence[int], ids: Sequence[int], size: int, *, check_segment_crcs: bool
) -> tuple[dict[int, Reply], FastReplyDefect | None]:
    """Split a Fast Sync Read reply (as :func:`build_fast_read_reply` lays it out) into per-motor replies,
    locating the first bad segment.

    With ``check_segment_crcs`` every segment's running CRC is checked: needed only for a reply whose packet CRC
    failed, since a good packet CRC covers every byte before it.
    """
    replies: dict[int, Reply] = {}
    if (
        len(rx) <= STATUS_INSTRUCTION_INDEX
        or rx[STATUS_ID_INDEX] != BROADCAST_ID
        or rx[STATUS_INSTRUCTION_INDEX] != Instruction.STATUS
    ):
        return replies, FastReplyDefect(0, len(rx) == 0, "no Fast Sync Read status packet")
    running_crc, crc_from = 0, 0
    stride = size + FAST_SEGMENT_OVERHEAD
    for index, motor_id in enumerate(ids):
        start = FAST_REPLY_HEAD + index * stride
        crc_at = start + 2 + size
        if crc_at + _CRC_SIZE > len(rx):
            return replies, FastReplyDefect(index, True, f"reply ended before motor {motor_id}'s data")
        if rx[start + 1] != motor_id:
            # A motor that stays silent leaves out its segment: the next one belongs to a later motor.
            skipped = rx[start + 1] in ids[index + 1 :]
            return replies, FastReplyDefect(
                index, skipped, f"no segment from motor {motor_id} (found ID {rx[start + 1]})"
            )
        if check_segment_crcs:
            # The running CRC runs from the first header byte up to each segment's CRC, earlier CRCs included.
            running_crc = crc16(bytes(rx[crc_from:crc_at]), running_crc)
            crc_from = crc_at
            if running_crc != rx[crc_at] | rx[crc_at + 1] << 8:
                return replies, FastReplyDefect(index, False, f"CRC mismatch in motor {motor_id}'s segment")
        replies[motor_id] = Reply(rx[start], bytes(rx[start + 2 : crc_at]))
    expected_length = FAST_REPLY_HEAD + len(ids) * stride
    if len(rx) != expected_length:
        return replies, FastReplyDefect(len(ids) - 1, False, f"reply is {len(rx)} bytes, expected {expected_length}")
    return replies, None


def corrupt_crc(frame: bytes) -> bytes:
    """``frame`` with its final CRC wrong, as line noise would leave it."""
    return frame[:-2] + bytes((frame[-2] ^ 0x5A, frame[-1] ^ 0xA5))


def decode_packet(frame: bytes) -> Packet:
    """Decode exactly one complete packet; :class:`FrameError` says why it is not valid."""
    if len(frame) < _HEADER_AND_LENGTH + MIN_INSTRUCTION_LENGTH:
        raise FrameError(f"{len(frame)} bytes is shorter than the smallest packet")
    if frame[:3] != _SYNC:
        raise FrameError(f"bad header {frame[:3].hex(' ')}")
    if frame[3] != 0x00:
        raise FrameError(f"reserved byte is 0x{frame[3]:02X}, not 0x00")
    packet_id = frame[4]
    if not (packet_id <= MAX_ID or packet_id == BROADCAST_ID):
        raise FrameError(f"packet ID 0x{packet_id:02X} is not valid")
    length = frame[5] | frame[6] << 8
    if length < MIN_INSTRUCTION_LENGTH or len(frame) != _HEADER_AND_LENGTH + length:
        raise FrameError(f"LEN {length} does not match a {len(frame)}-byte frame")
    received = frame[-2] | frame[-1] << 8
    computed = crc16(memoryview(frame)[:-2])
    if received != computed:
        raise FrameError(f"CRC 0x{received:04X} != computed 0x{computed:04X}")
    instruction = frame[7]
    body = frame[8:-2]
    # A status packet from the broadcast ID can only be a fast read reply, which is sent unstuffed.
    is_fast_reply = instruction == Instruction.STATUS and packet_id == BROADCAST_ID
    params = body if is_fast_reply else unstuff(body)
    if instruction == Instruction.STATUS and not params:
        raise FrameError("status packet without an error byte")
    return Packet(packet_id, instruction, params)


class PacketParser:
    """Turns a byte stream into packets, resynchronising on the next header after garbage or a bad frame.

    Not thread-safe: one reader feeds it. :meth:`feed` never raises; a frame that cannot be decoded comes back
    as a :class:`FrameError` in the output, in stream order, so a caller can count or log it and carry on.
    """

    def __init__(self, max_length: int = DEFAULT_MAX_LENGTH) -> None:
        self._max_length = max_length
        self._buffer = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held back as the possible start of a packet."""
        return len(self._buffer)

    def feed(self, data: bytes) -> list[Packet | FrameError]:
        """Add bytes; return the packets (and the frame errors) they complete."""
        self._buffer += data
        return self._drain()

    def expire(self) -> list[Packet | FrameError]:
        """The line went idle: a partial packet at the front will never complete, so drop it and rescan.

        Returns what rescanning finds, e.g. a valid packet that a truncated one's LEN had swallowed.
        """
        out: list[Packet | FrameError] = []
        while self._buffer:
            if self._buffer.startswith(_SYNC):
                out.append(FrameError(f"truncated packet: {len(self._buffer)} bytes, then silence"))
            del self._buffer[0]
            out += self._drain()
        return out

    def _drain(self) -> list[Packet | FrameError]:
        out: list[Packet | FrameError] = []
        buf = self._buffer
        while True:
            start = buf.find(_SYNC)
            if start < 0:
                # Keep a trailing FF or FF FF: it may be the beginning of the next header.
                keep = 2 if buf.endswith(b"\xff\xff") else 1 if buf.endswith(b"\xff") else 0
                del buf[: len(buf) - keep]
                return out
            del buf[:start]
            if len(buf) < _HEADER_AND_LENGTH:
                return out
            problem = self._header_problem(buf)
            if problem is not None:
                out.append(FrameError(problem))
                del buf[0]
                continue
            total = _HEADER_AND_LENGTH + (buf[5] | buf[6] << 8)
            if len(buf) < total:
                return out
            try:
                out.append(decode_packet(bytes(buf[:total])))
            except FrameError as exc:
                # Drop only the first byte: a real packet may start inside the bytes this bad one claimed.
                out.append(exc)
                del buf[0]
                continue
            del buf[:total]

    def _header_problem(self, buf: bytearray) -> str | None:
        if buf[3] == _STUFF_BYTE:
            return "FF FF FD FD is stuffed data, not a header"
        if buf[3] != 0x00:
            return f"reserved byte is 0x{buf[3]:02X}, not 0x00"
        if not (buf[4] <= MAX_ID or buf[4] == BROADCAST_ID):
            return f"packet ID 0x{buf[4]:02X} is not valid"
        length = buf[5] | buf[6] << 8
        if length < MIN_INSTRUCTION_LENGTH:
            return f"LEN {length} is shorter than an instruction and its CRC"
        if length > self._max_length:
            return f"LEN {length} exceeds the {self._max_length}-byte bound"
        return None


def stuff_instruction(frame: bytes) -> bytes:
    """A complete instruction packet as dynamixel-sdk 4.1 builds it (never stuffed: see the module docstring),
    stuffed as the e-Manual's transmission order asks, with LEN and CRC over the stuffed bytes. A packet with no
    FF FF FD after its header, or one that is not a well-formed packet, comes back as it is."""
    if len(frame) < _HEADER_AND_LENGTH + MIN_INSTRUCTION_LENGTH or not frame.startswith(HEADER):
        return frame
    body = frame[_HEADER_AND_LENGTH:-_CRC_SIZE]
    if _SYNC not in body or _HEADER_AND_LENGTH + (frame[5] | frame[6] << 8) != len(frame):
        return frame
    return _frame(frame[4], stuff(body))
