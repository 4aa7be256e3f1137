"""Xbus framing: ``FA | BID | MID | LEN [| LENH LENL] | payload | CS``.

:func:`build_frame` encodes, :func:`decode_frame` checks one complete frame strictly, and :class:`XbusParser`
turns an arbitrary byte stream (split anywhere, with garbage and corruption) into frames. Corruption is counted,
never raised: on a serial link it is weather, not an exception. The only exception decoding raises is
:class:`drivers.errors.FrameError`.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.errors import FrameError

PREAMBLE = 0xFA
BID_MASTER = 0xFF
"""Bus identifier of point-to-point traffic: every MTi on its own serial port uses it, both directions."""
EXTENDED_LENGTH = 0xFF
"""A LEN byte of 0xFF announces a two-byte big-endian length."""
MAX_PAYLOAD = 2048
"""Largest payload the parser waits for. A false preamble in noise can announce up to 65535 bytes; without a
bound the parser would sit on real frames until that many bytes had arrived."""

_PREAMBLE_BYTES = bytes([PREAMBLE])


@dataclass(frozen=True, slots=True)
class Frame:
    bid: int
    mid: int
    payload: bytes


def checksum(body: bytes | bytearray | memoryview) -> int:
    """The CS byte for ``body`` = BID through the last payload byte, so that Σ(BID … CS) ≡ 0 (mod 256)."""
    return -sum(body) & 0xFF


def build_frame(mid: int, payload: bytes = b"", bid: int = BID_MASTER) -> bytes:
    """One complete frame; payloads of 255 bytes or more use the extended length.

    Raises ValueError for a payload over 65535 bytes or a MID/BID outside a byte (programming errors).
    """
    if not (0 <= mid <= 0xFF and 0 <= bid <= 0xFF):
        raise ValueError(f"MID and BID are bytes, got MID {mid}, BID {bid}")
    n = len(payload)
    if n < EXTENDED_LENGTH:
        header = bytes((bid, mid, n))
    elif n <= 0xFFFF:
        header = bytes((bid, mid, EXTENDED_LENGTH, n >> 8, n & 0xFF))
    else:
        raise ValueError(f"Xbus payload of {n} bytes exceeds 65535")
    body = header + payload
    return bytes((PREAMBLE,)) + body + bytes((checksum(body),))


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one frame (nothing before or after it); raises FrameError on any defect."""
    if len(data) < 5 or data[0] != PREAMBLE:
        raise FrameError(f"not an Xbus frame: {len(data)} bytes starting {data[:1].hex() or 'empty'}")
    length, header = data[3], 4
    if length == EXTENDED_LENGTH:
        if len(data) < 7:
            raise FrameError("extended-length frame truncated in its header")
        length, header = (data[4] << 8) | data[5], 6
    if len(data) != header + length + 1:
        raise FrameError(f"frame is {len(data)} bytes, its header announces {header + length + 1}")
    if sum(data[1:]) & 0xFF:
        raise FrameError(f"bad checksum 0x{data[-1]:02X} (expected 0x{checksum(data[1:-1]):02X})")
    return Frame(bid=data[1], mid=data[2], payload=bytes(data[header:-1]))


class XbusParser:
    """Incremental frame extraction with resynchronisation; not thread-safe (one reader owns it).

    A candidate frame that fails its checksum costs only its preamble byte: scanning resumes one byte later,
    so a real frame hidden inside a false start is still found.
    """

    def __init__(self, *, bid: int | None = BID_MASTER, max_payload: int = MAX_PAYLOAD) -> None:
        """``bid``: the only bus identifier accepted (None accepts any); ``max_payload`` in bytes."""
        self._bid = bid
        self._max_payload = max_payload
        self._buf = bytearray()
        self._in_sync = True
        self.frames = 0
        self.bad_checksums = 0
        self.resyncs = 0
        """Times sync was lost: a run of discarded bytes counts once, however long."""
        self.bytes_discarded = 0

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    @property
    def missing(self) -> int:
        """At least how many more bytes the frame begun in the buffer needs (0 with none begun): its whole length
        once its header has come, else what the shortest frame (or extended header) still lacks."""
        buf, n = self._buf, len(self._buf)
        if n == 0:
            return 0
        if n < 4:
            return 5 - n
        if buf[3] != EXTENDED_LENGTH:
            return max(0, 4 + buf[3] + 1 - n)
        if n < 6:
            return 7 - n
        return max(0, 6 + min((buf[4] << 8) | buf[5], self._max_payload) + 1 - n)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add received bytes; return every frame they complete, in order. Never raises on content."""
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        n = len(buf)
        pos = 0
        while pos < n:
            if buf[pos] != PREAMBLE:
                start = buf.find(_PREAMBLE_BYTES, pos)
                self._discard((n if start < 0 else start) - pos)
                if start < 0:
                    pos = n
                    break
                pos = start
            if n - pos < 4:
                break
            if self._bid is not None and buf[pos + 1] != self._bid:
                self._discard(1)
                pos += 1
                continue
            length, header = buf[pos + 3], 4
            if length == EXTENDED_LENGTH:
                if n - pos < 6:
                    break
                length, header = (buf[pos + 4] << 8) | buf[pos + 5], 6
            if length > self._max_payload:
                self._discard(1)
                pos += 1
                continue
            end = pos + header + length + 1
            if end > n:
                break
            if sum(buf[pos + 1 : end]) & 0xFF:
                self.bad_checksums += 1
                self._discard(1)
                pos += 1
                continue
            frames.append(Frame(bid=buf[pos + 1], mid=buf[pos + 2], payload=bytes(buf[pos + header : end - 1])))
            self.frames += 1
            self._in_sync = True
            pos = end
        del buf[:pos]
        return frames

    def _discard(self, n_bytes: int) -> None:
        if n_bytes <= 0:
            return
        self.bytes_discarded += n_bytes
        if self._in_sync:
            self.resyncs += 1
            self._in_sync = False
