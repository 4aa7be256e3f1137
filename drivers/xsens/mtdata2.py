"""MTData2 (MID 0x36) payloads and the SetOutputConfiguration payload that asks for them.

An MTData2 payload is a sequence of items ``XDI (u16) | size (u8) | data``, big-endian. The XDI's low nibble
selects the number format (bits 0-1: 0 float32, 3 float64; 1 and 2 are fixed point) and the coordinate frame
(bits 2-3: 0 ENU); items this module does not read, including other formats, are skipped by their size and
listed in :attr:`MtData2.skipped`. Decoding raises only :class:`drivers.errors.FrameError`.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from drivers.errors import FrameError

Vec3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]


class Xdi(IntEnum):
    """Data identifiers this driver uses (float32 and ENU where a format applies)."""

    PACKET_COUNTER = 0x1020
    SAMPLE_TIME_FINE = 0x1060
    QUATERNION = 0x2010
    ACCELERATION = 0x4020
    FREE_ACCELERATION = 0x4030
    RATE_OF_TURN = 0x8020
    STATUS_WORD = 0xE020


FLOAT64 = 0x3
"""Format bits that turn a float32 XDI into its float64 variant."""

EVERY_PACKET_HZ = 0xFFFF
"""Output frequency for PacketCounter and SampleTimeFine: they have no rate of their own and ride along in every
packet. Per Xsens' XsOutputConfiguration documentation, 0xFFFF on input means "the maximum frequency" for a data
type, and reported back it means "sent with every packet"."""

SAMPLE_TIME_FINE_TICK_S = 1e-4
"""SampleTimeFine counts 100 µs ticks."""

STANDARD_XDIS: tuple[Xdi, ...] = (
    Xdi.PACKET_COUNTER,
    Xdi.SAMPLE_TIME_FINE,
    Xdi.QUATERNION,
    Xdi.ACCELERATION,
    Xdi.FREE_ACCELERATION,
    Xdi.RATE_OF_TURN,
    Xdi.STATUS_WORD,
)
"""What the driver configures: every field of an ImuSample (payload 83 bytes, frame 88 bytes)."""

_TIMESTAMPS = frozenset({Xdi.PACKET_COUNTER, Xdi.SAMPLE_TIME_FINE})


@dataclass(frozen=True, slots=True)
class MtData2:
    """One MTData2 packet; an item absent from the packet is None."""

    packet_counter: int | None = None
    """u16, wraps at 65536."""
    sample_time_fine: int | None = None
    """Device sample clock in 100 µs ticks (u32, wraps)."""
    quaternion_wxyz: Quaternion | None = None
    """Sensor to ENU."""
    acceleration_m_s2: Vec3 | None = None
    """Specific force in the sensor frame, gravity included."""
    free_acceleration_m_s2: Vec3 | None = None
    """Gravity removed, ENU frame."""
    rate_of_turn_rad_s: Vec3 | None = None
    status_word: int | None = None
    skipped: tuple[int, ...] = ()
    """XDIs present in the packet but not decoded."""


# XDI → (MtData2 field, layout of the data). float64 variants share the field.
_ITEMS: dict[int, tuple[str, struct.Struct]] = {
    Xdi.PACKET_COUNTER: ("packet_counter", struct.Struct(">H")),
    Xdi.SAMPLE_TIME_FINE: ("sample_time_fine", struct.Struct(">I")),
    Xdi.STATUS_WORD: ("status_word", struct.Struct(">I")),
}
for _xdi, _field, _count in (
    (Xdi.QUATERNION, "quaternion_wxyz", 4),
    (Xdi.ACCELERATION, "acceleration_m_s2", 3),
    (Xdi.FREE_ACCELERATION, "free_acceleration_m_s2", 3),
    (Xdi.RATE_OF_TURN, "rate_of_turn_rad_s", 3),
):
    _ITEMS[_xdi] = (_field, struct.Struct(f">{_count}f"))
    _ITEMS[_xdi | FLOAT64] = (_field, struct.Struct(f">{_count}d"))
_SCALAR_FIELDS = frozenset({"packet_counter", "sample_time_fine", "status_word"})
_ITEM_HEADER = struct.Struct(">HB")


def decode(payload: bytes) -> MtData2:
    """Decode an MTData2 payload; FrameError when an item is truncated or a known item has the wrong size."""
    fields: dict[str, Any] = {}
    skipped: list[int] = []
    pos, n = 0, len(payload)
    while pos < n:
        if n - pos < 3:
            raise FrameError(f"MTData2 item header truncated at byte {pos} of {n}")
        xdi = (payload[pos] << 8) | payload[pos + 1]
        size = payload[pos + 2]
        start = pos + 3
        pos = start + size
        if pos > n:
            raise FrameError(f"MTData2 item 0x{xdi:04X} announces {size} bytes, {n - start} remain")
        item = _ITEMS.get(xdi)
        if item is None:
            skipped.append(xdi)
            continue
        name, layout = item
        if size != layout.size:
            raise FrameError(f"MTData2 item 0x{xdi:04X} ({name}) is {size} bytes, expected {layout.size}")
        values = layout.unpack_from(payload, start)
        fields[name] = values[0] if name in _SCALAR_FIELDS else values
    return MtData2(**fields, skipped=tuple(skipped))


def encode(data: MtData2, xdis: Sequence[int] = STANDARD_XDIS) -> bytes:
    """The payload carrying ``xdis`` in that order; ValueError if one is unknown or absent from ``data``."""
    parts: list[bytes] = []
    for xdi in xdis:
        item = _ITEMS.get(xdi)
        if item is None:
            raise ValueError(f"cannot encode MTData2 item 0x{xdi:04X}")
        name, layout = item
        value = getattr(data, name)
        if value is None:
            raise ValueError(f"MTData2 item 0x{xdi:04X} requested but {name} is None")
        try:
            packed = layout.pack(value) if name in _SCALAR_FIELDS else layout.pack(*value)
        except struct.error as exc:
            raise ValueError(f"{name}={value!r} does not fit item 0x{xdi:04X}: {exc}") from exc
        parts.append(_ITEM_HEADER.pack(xdi, layout.size) + packed)
    return b"".join(parts)


def is_decoded(xdi: int) -> bool:
    """Whether :func:`decode` reads this XDI (rather than skipping it)."""
    return xdi in _ITEMS


# --- SetOutputConfiguration (MID 0xC0): [XDI u16, output frequency u16] × n --------------------------------

OutputConfiguration = tuple[tuple[int, int], ...]
"""(XDI, output frequency in Hz or :data:`EVERY_PACKET_HZ`) pairs, in output order."""

_CONFIG_ENTRY = struct.Struct(">HH")


def standard_output_configuration(rate_hz: int, xdis: Sequence[int] = STANDARD_XDIS) -> OutputConfiguration:
    """``xdis`` at ``rate_hz``, the timestamps at :data:`EVERY_PACKET_HZ`."""
    if not 1 <= rate_hz < EVERY_PACKET_HZ:
        raise ValueError(f"output rate {rate_hz} Hz out of range")
    return tuple((xdi, EVERY_PACKET_HZ if xdi in _TIMESTAMPS else rate_hz) for xdi in xdis)


def encode_output_configuration(config: OutputConfiguration) -> bytes:
    return b"".join(_CONFIG_ENTRY.pack(xdi, hz) for xdi, hz in config)


def decode_output_configuration(payload: bytes) -> OutputConfiguration:
    if len(payload) % _CONFIG_ENTRY.size:
        raise FrameError(f"SetOutputConfiguration payload of {len(payload)} bytes is not a multiple of 4")
    return tuple((xdi, hz) for xdi, hz in (_CONFIG_ENTRY.unpack_from(payload, i) for i in range(0, len(payload), 4)))
