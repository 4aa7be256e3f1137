"""Xbus framing: encoding, strict decoding, and the stream parser's resynchronisation."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import FrameError
from drivers.xsens.xbus import MAX_PAYLOAD, Frame, XbusParser, build_frame, checksum, decode_frame

EXAMPLE = bytes.fromhex(
    "FA FF 36 44 10 20 02 00 01 10 60 04 00 00 27 10 20 10 10 3F 80 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
    " 40 20 0C 00 00 00 00 00 00 00 00 41 1C F5 C3 80 20 0C 00 00 00 00 00 00 00 00 00 00 00 00 E0 20 04 00 00"
    " 00 03 76"
)
"""A level, still MTi's frame, as the Xsens protocol documentation gives it."""

PROPERTY = settings(deadline=None, max_examples=150)


def test_recorded_commands_are_reproduced() -> None:
    assert build_frame(0x30) == bytes.fromhex("FA FF 30 00 D1")
    assert build_frame(0x10) == bytes.fromhex("FA FF 10 00 F1")


def test_example_frame_checksum_and_decode() -> None:
    assert len(EXAMPLE) == 73
    assert checksum(EXAMPLE[1:-1]) == EXAMPLE[-1] == 0x76
    frame = decode_frame(EXAMPLE)
    assert (frame.bid, frame.mid, len(frame.payload)) == (0xFF, 0x36, 0x44)
    assert build_frame(frame.mid, frame.payload) == EXAMPLE


@pytest.mark.parametrize("size", [254, 255, 256, 1000, MAX_PAYLOAD])
def test_extended_length_round_trip(size: int) -> None:
    payload = bytes(i & 0xFF for i in range(size))
    raw = build_frame(0x36, payload)
    assert (raw[3] == 0xFF) == (size >= 255)
    if size >= 255:
        assert int.from_bytes(raw[4:6], "big") == size
    assert decode_frame(raw) == Frame(0xFF, 0x36, payload)
    assert XbusParser().feed(raw) == [Frame(0xFF, 0x36, payload)]


def test_build_rejects_oversized_payload() -> None:
    with pytest.raises(ValueError):
        build_frame(0x36, bytes(0x10000))


@pytest.mark.parametrize(
    "raw",
    [
        b"",
        b"\xfa",
        EXAMPLE[:-1],
        EXAMPLE + b"\x00",
        EXAMPLE[:-1] + b"\x77",
        b"\x00" + EXAMPLE[1:],
        b"\xfa\xff\x36\xff\x00",
    ],
)
def test_decode_frame_rejects_defects(raw: bytes) -> None:
    with pytest.raises(FrameError):
        decode_frame(raw)


def test_parser_byte_by_byte() -> None:
    parser = XbusParser()
    frames = [f for byte in EXAMPLE * 3 for f in parser.feed(bytes([byte]))]
    assert [f.mid for f in frames] == [0x36] * 3
    assert (parser.resyncs, parser.bad_checksums, parser.buffered) == (0, 0, 0)


def test_parser_resyncs_after_garbage_and_counts_once_per_loss() -> None:
    parser = XbusParser()
    frames = parser.feed(b"\x01\x02\x03" + EXAMPLE + b"\x55\x66" + EXAMPLE)
    assert len(frames) == 2
    assert parser.resyncs == 2
    assert parser.bytes_discarded == 5


def test_bad_checksum_is_counted_and_next_frame_found() -> None:
    parser = XbusParser()
    corrupt = EXAMPLE[:-1] + bytes([EXAMPLE[-1] ^ 1])
    frames = parser.feed(corrupt + EXAMPLE)
    assert [f.payload for f in frames] == [EXAMPLE[4:-1]]
    assert parser.bad_checksums == 1


def test_frame_hidden_inside_false_start_is_recovered() -> None:
    # A false preamble announcing a long payload swallows the real frame, which is found again afterwards.
    false_start = b"\xfa\xff\x36\x50"
    parser = XbusParser()
    frames = parser.feed(false_start + EXAMPLE + bytes(80))
    assert EXAMPLE[4:-1] in [f.payload for f in frames]


def test_other_bus_ids_and_absurd_lengths_are_skipped_without_waiting() -> None:
    parser = XbusParser()
    frames = parser.feed(b"\xfa\x01\x36\x00" + b"\xfa\xff\x36\xff\xff\xff" + EXAMPLE)
    assert len(frames) == 1
    assert parser.buffered == 0


@PROPERTY
@given(st.lists(st.binary(max_size=300), max_size=20))
def test_parser_survives_any_stream(chunks: list[bytes]) -> None:
    parser = XbusParser()
    for chunk in chunks:
        for frame in parser.feed(chunk):
            assert 0 <= frame.mid <= 0xFF
    assert parser.buffered <= MAX_PAYLOAD + 7


@PROPERTY
@given(garbage=st.binary(max_size=400), split=st.integers(min_value=0, max_value=10_000))
def test_valid_frame_after_garbage_is_recovered(garbage: bytes, split: int) -> None:
    # Garbage may end in a false start that only a later byte disproves; a quiet line (padding) does that.
    stream = garbage + EXAMPLE + bytes(MAX_PAYLOAD + 8)
    cut = split % (len(stream) + 1)
    parser = XbusParser()
    frames = parser.feed(stream[:cut]) + parser.feed(stream[cut:])
    assert EXAMPLE[4:-1] in [f.payload for f in frames if f.mid == 0x36]


@PROPERTY
@given(
    payloads=st.lists(st.binary(max_size=300), min_size=1, max_size=5),
    flips=st.lists(st.tuples(st.integers(min_value=0), st.integers(min_value=1, max_value=255)), max_size=5),
    cut=st.integers(min_value=0),
)
def test_corrupted_and_truncated_streams(payloads: list[bytes], flips: list[tuple[int, int]], cut: int) -> None:
    stream = bytearray(b"".join(build_frame(0x36, p) for p in payloads))
    for index, mask in flips:
        stream[index % len(stream)] ^= mask
    del stream[cut % (len(stream) + 1) :]
    parser = XbusParser()
    frames = parser.feed(bytes(stream))
    if not flips:
        assert [f.payload for f in frames] == payloads[: len(frames)]


@PROPERTY
@given(st.binary(max_size=600))
def test_decode_frame_raises_only_frame_error(raw: bytes) -> None:
    with contextlib.suppress(FrameError):
        decode_frame(raw)


def test_missing_counts_down_to_the_end_of_the_frame_begun() -> None:
    """What the IMU reader sleeps for: the bytes still to cross the wire before the frame in hand is complete."""
    parser = XbusParser()
    assert parser.missing == 0
    seen = []
    for byte in EXAMPLE:
        parser.feed(bytes([byte]))
        seen.append(parser.missing)
    assert seen[:3] == [4, 3, 2]  # the header not yet read: the shortest frame's remainder
    assert seen[3:] == [len(EXAMPLE) - k for k in range(4, len(EXAMPLE) + 1)]


@PROPERTY
@given(size=st.integers(min_value=0, max_value=600), split=st.integers(min_value=0, max_value=700))
def test_missing_is_never_more_than_the_rest_of_a_real_frame(size: int, split: int) -> None:
    frame = build_frame(0x36, bytes(size))
    split = min(split, len(frame))
    parser = XbusParser()
    parser.feed(frame[:split])
    header = 6 if size >= 255 else 4
    assert 0 <= parser.missing <= len(frame) - split
    if split >= header:
        assert parser.missing == len(frame) - split
