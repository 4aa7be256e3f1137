"""The Protocol 2.0 codec: known vectors from the e-Manual, and cross-checks against dynamixel-sdk's own codec."""

from __future__ import annotations

import pytest
from dynamixel_sdk import PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.dynamixel import protocol
from drivers.dynamixel.control_table import BROADCAST_ID, Instruction
from drivers.dynamixel.protocol import FastReplyEntry, Packet, PacketParser
from drivers.errors import FrameError

SDK = PacketHandler(2.0)
_FAST = settings(deadline=None, max_examples=150)


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# --- CRC ----------------------------------------------------------------------------------------------------


def test_crc_check_value() -> None:
    assert protocol.crc16(b"123456789") == 0xFEE8


@pytest.mark.parametrize(
    ("frame_hex", "what"),
    [
        ("FF FF FD 00 01 03 00 01 19 4E", "ping ID 1"),
        ("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D", "ping status, model 1030, firmware 38"),
        ("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15", "read present position"),
        ("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0", "read status"),
        ("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA", "sync read"),
        ("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87", "sync write"),
        ("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05", "bulk read"),
    ],
)
def test_emanual_examples_decode_and_rebuild(frame_hex: str, what: str) -> None:
    frame = h(frame_hex)
    packet = protocol.decode_packet(frame)
    if packet.is_status:
        rebuilt = protocol.build_status(packet.packet_id, packet.error, packet.data)
    else:
        rebuilt = protocol.build_instruction(packet.packet_id, packet.instruction, packet.params)
    assert rebuilt == frame, what


@_FAST
@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_matches_sdk(data: bytes, seed: int) -> None:
    assert protocol.crc16(data, seed) == SDK.updateCRC(seed, list(data), len(data))


# --- stuffing -----------------------------------------------------------------------------------------------

_stuffy = st.lists(st.sampled_from([b"\xff", b"\xfd", b"\x00", b"\xff\xff\xfd", b"\x55"]), max_size=40).map(b"".join)


@_FAST
@given(_stuffy)
def test_stuffing_round_trip(payload: bytes) -> None:
    stuffed = protocol.stuff(payload)
    assert protocol.unstuff(stuffed) == payload
    assert len(stuffed) == len(payload) + payload.count(b"\xff\xff\xfd")


@_FAST
@given(st.integers(0, 252), st.sampled_from([0x02, 0x03, 0x83]), _stuffy)
def test_instruction_packet_matches_sdk(packet_id: int, instruction: int, params: bytes) -> None:
    # The SDK stuffs a packet in place (LEN from the unstuffed params), then computes the CRC at send time.
    length = len(params) + 3
    raw = [0xFF, 0xFF, 0xFD, 0x00, packet_id, length & 0xFF, length >> 8, instruction, *params, 0, 0]
    stuffed = SDK.addStuffing(raw)
    crc = SDK.updateCRC(0, stuffed, len(stuffed) - 2)
    expected = bytes(stuffed[:-2]) + crc.to_bytes(2, "little")
    assert protocol.build_instruction(packet_id, instruction, params) == expected
    assert protocol.decode_packet(expected) == Packet(packet_id, instruction, params)
    if b"\xff\xfd\xfd" not in params:  # see test_sdk_remove_stuffing_misreads_ff_fd_fd
        assert bytes(SDK.removeStuffing(list(expected)))[8 : 8 + len(params)] == params


def test_sdk_remove_stuffing_misreads_ff_fd_fd() -> None:
    """dynamixel-sdk 4.1 unstuffs in place and then looks back at bytes it has already shifted: after one
    stuffed FD, a later FF FD FD loses its FD. Our codec decodes it; the driver should know the SDK does not."""
    params = h("FF FF FD FF FD FD")
    frame = protocol.build_instruction(1, Instruction.WRITE, params)
    assert protocol.decode_packet(frame).params == params
    assert bytes(SDK.removeStuffing(list(frame)))[8 : 8 + len(params)] != params


def test_status_packet_is_stuffed() -> None:
    frame = protocol.build_status(1, 0, h("FF FF FD 00"))
    assert frame[:9] == h("FF FF FD 00 01 09 00 55 00")
    assert frame[9:14] == h("FF FF FD FD 00")
    assert protocol.decode_packet(frame).data == h("FF FF FD 00")


def test_builders_refuse_bad_ids() -> None:
    with pytest.raises(FrameError):
        protocol.build_status(0xFD, 0)
    with pytest.raises(FrameError):
        protocol.build_instruction(0xFF, Instruction.PING)


# --- fast read reply ----------------------------------------------------------------------------------------


def test_fast_read_reply_layout() -> None:
    entries = [FastReplyEntry(1, 0, h("A6 00 00 00")), FastReplyEntry(2, 0x80, h("FF FF FD 00"))]
    frame = protocol.build_fast_read_reply(entries)
    assert frame[:8] == h("FF FF FD 00 FE 11 00 55")  # LEN = 1 + 2 x (4 + 4)
    first_crc_at = 8 + 6
    assert frame[8:first_crc_at] == h("00 01 A6 00 00 00")
    assert frame[first_crc_at : first_crc_at + 2] == protocol.crc16(frame[:first_crc_at]).to_bytes(2, "little")
    # Unstuffed, and the last inner CRC is the packet CRC.
    assert frame[first_crc_at + 2 : -2] == h("80 02 FF FF FD 00")
    assert frame[-2:] == protocol.crc16(frame[:-2]).to_bytes(2, "little")
    packet = protocol.decode_packet(frame)
    assert packet.packet_id == BROADCAST_ID and packet.is_status
    assert len(packet.params) == 0x11 - 3  # the last entry's CRC is the packet CRC, not a parameter


def test_fast_read_reply_can_announce_missing_motors() -> None:
    frame = protocol.build_fast_read_reply([FastReplyEntry(1, 0, b"\x01")], length=1 + 2 * 5)
    assert frame[5] == 11 and len(frame) == 7 + 1 + 5


def test_corrupt_crc_fails_decoding() -> None:
    with pytest.raises(FrameError, match="CRC"):
        protocol.decode_packet(protocol.corrupt_crc(protocol.build_status(3, 0, b"\x01\x02")))


# --- stream parser ------------------------------------------------------------------------------------------

PING_1 = h("FF FF FD 00 01 03 00 01 19 4E")


def packets(items: list[Packet | FrameError]) -> list[Packet]:
    return [item for item in items if isinstance(item, Packet)]


def test_parser_byte_by_byte() -> None:
    parser = PacketParser()
    out: list[Packet | FrameError] = []
    for byte in PING_1 + PING_1:
        out += parser.feed(bytes((byte,)))
    assert out == [Packet(1, Instruction.PING, b"")] * 2
    assert parser.pending == 0


def test_parser_resynchronises_after_garbage() -> None:
    parser = PacketParser()
    out = parser.feed(h("00 FF 12 FF FF FD 07 FF") + PING_1)
    assert packets(out) == [Packet(1, Instruction.PING, b"")]
    assert any(isinstance(item, FrameError) for item in out)


@pytest.mark.parametrize(
    "frame",
    [
        protocol.corrupt_crc(PING_1),
        h("FF FF FD 01 01 03 00 01 19 4E"),  # reserved byte
        h("FF FF FD 00 FD 03 00 01 00 00"),  # ID
        h("FF FF FD 00 01 02 00 01 00"),  # LEN too short
        h("FF FF FD 00 01 FF 7F 01"),  # LEN beyond the bound
    ],
)
def test_parser_reports_bad_frames_then_recovers(frame: bytes) -> None:
    out = PacketParser().feed(frame + PING_1)
    assert isinstance(out[0], FrameError)
    assert packets(out) == [Packet(1, Instruction.PING, b"")]


def test_parser_expire_recovers_packet_swallowed_by_truncated_one() -> None:
    parser = PacketParser()
    truncated = h("FF FF FD 00 01 40 00 03")  # announces 64 bytes, then the line goes quiet
    assert parser.feed(truncated + PING_1) == []
    out = parser.expire()
    assert isinstance(out[0], FrameError)
    assert packets(out) == [Packet(1, Instruction.PING, b"")]
    assert parser.pending == 0


_INSTRUCTIONS = [i for i in Instruction if i != Instruction.STATUS]
_valid_frames = st.builds(protocol.build_instruction, st.integers(0, 252), st.sampled_from(_INSTRUCTIONS), _stuffy)


@st.composite
def _damaged_streams(draw: st.DrawFn) -> bytes:
    parts = []
    for frame in draw(st.lists(_valid_frames, max_size=5)):
        action = draw(st.sampled_from(["keep", "truncate", "flip", "garbage"]))
        part = frame
        if action == "truncate":
            part = frame[: draw(st.integers(0, len(frame) - 1))]
        elif action == "flip":
            i = draw(st.integers(0, len(frame) - 1))
            part = frame[:i] + bytes((frame[i] ^ draw(st.integers(1, 255)),)) + frame[i + 1 :]
        elif action == "garbage":
            part = draw(st.binary(max_size=30))
        parts.append(part)
    return b"".join(parts)


@_FAST
@given(_damaged_streams() | st.binary(max_size=200), st.lists(st.integers(1, 40), max_size=20))
def test_parser_only_ever_yields_packets_or_frame_errors(stream: bytes, chunks: list[int]) -> None:
    whole = PacketParser()
    expected = whole.feed(stream) + whole.expire()
    chunked = PacketParser()
    got: list[Packet | FrameError] = []
    offset = 0
    for size in [*chunks, len(stream)]:
        got += chunked.feed(stream[offset : offset + size])
        offset += size
    got += chunked.expire()
    assert all(isinstance(item, Packet | FrameError) for item in got)
    # Chunking never changes what comes out.
    assert packets(got) == packets(expected)


@_FAST
@given(_damaged_streams() | st.binary(max_size=200), _valid_frames)
def test_valid_packet_after_garbage_is_recovered(garbage: bytes, frame: bytes) -> None:
    parser = PacketParser()
    out = parser.feed(garbage + frame) + parser.expire()
    # The one way to lose it: a header in the garbage whose length reaches into the frame, with a CRC that
    # happens to match over those bytes (1 in 65536). No parser of this protocol can tell that packet apart.
    assert protocol.decode_packet(frame) in packets(out) or _valid_packet_across(garbage + frame, len(garbage))


def _valid_packet_across(stream: bytes, boundary: int) -> bool:
    for i in range(max(0, boundary - 2)):
        if stream[i : i + 3] != b"\xff\xff\xfd" or len(stream) < i + 7:
            continue
        end = i + 7 + (stream[i + 5] | stream[i + 6] << 8)
        if boundary < end <= len(stream):
            try:
                protocol.decode_packet(stream[i:end])
            except FrameError:
                continue
            return True
    return False


def _unstuffed_instruction(packet_id: int, instruction: int, params: bytes) -> bytes:
    """An instruction packet as dynamixel-sdk 4.1 builds it: LEN and CRC over the bytes as they are, no stuffing."""
    body = bytes((instruction,)) + params
    length = len(body) + 2
    head = protocol.HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    return head + body + protocol.crc16(body, protocol.crc16(head)).to_bytes(2, "little")


@settings(max_examples=300, deadline=None)
@given(params=st.binary(max_size=40) | st.sampled_from([b"\x74\x00\xff\xff\xfd\xff", b"\xff\xff\xfd\xfd\xff\xff\xfd"]))
def test_stuffing_what_the_sdk_sends_decodes_to_the_same_instruction(params: bytes) -> None:
    frame = _unstuffed_instruction(21, 0x03, params)
    sent = protocol.stuff_instruction(frame)
    assert sent == protocol.build_instruction(21, 0x03, params)
    assert protocol.decode_packet(sent).params == params
    assert (sent == frame) == (b"\xff\xff\xfd" not in bytes((0x03,)) + params)


def test_stuffing_leaves_what_is_not_a_whole_instruction_packet_alone() -> None:
    for frame in (b"", b"\xff\xff\xfd", b"\x00" * 12, _unstuffed_instruction(1, 3, b"\xff\xff\xfd\x00")[:-1]):
        assert protocol.stuff_instruction(frame) == frame
