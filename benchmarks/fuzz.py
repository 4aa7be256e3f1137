"""Fuzzing every parser that takes bytes from outside: Protocol 2.0 replies, Xbus frames and MTData2 payloads, and
every command payload.

``N`` inputs per parser, seeded. Each input is mutated from a valid one (bytes flipped, inserted, deleted,
duplicated; lengths and counts set to extremes) or is random bytes. The one thing counted is an exception the
parser's contract does not allow. The stream parsers (``PacketParser.feed``, ``XbusParser.feed``) never raise.
The frame decoders (``decode_packet``, ``parse_fast_sync_reply``, ``mtdata2.decode``) raise only FrameError, or
report a defect. The command parsers (``goatd.daemon.commands.parse``) raise only CommandRejected. ``escaped`` must
be 0 in every row.
"""

from __future__ import annotations

import contextlib
import json
import random
import time
from collections.abc import Callable
from typing import Final

from drivers.dynamixel import protocol
from drivers.dynamixel.protocol import FastReplyEntry, PacketParser
from drivers.errors import FrameError
from drivers.xsens import mtdata2
from drivers.xsens.mtdata2 import STANDARD_XDIS, MtData2
from drivers.xsens.xbus import XbusParser, build_frame
from goatd.daemon.commands import CommandRejected, parse, parse_morph, parse_reboot, parse_velocity

N: Final = 100_000
SEED: Final = 20261218
IDS: Final = (11, 12, 13, 14, 21, 22)


def _mutate(rng: random.Random, seed: bytes) -> bytes:
    data = bytearray(seed)
    for _ in range(rng.randrange(1, 6)):
        op = rng.randrange(7)
        i = rng.randrange(len(data) + 1)
        if op == 0 and data:
            data[min(i, len(data) - 1)] = rng.randrange(256)
        elif op == 1:
            data[i:i] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 8)))
        elif op == 2 and data:
            del data[i : i + rng.randrange(1, 8)]
        elif op == 3:
            data[i:i] = data[max(0, i - 8) : i]  # repeat a stretch: doubled headers, stuffing patterns
        elif op == 4:
            data[i:i] = rng.choice((b"\xff\xff\xfd\x00", b"\xff\xff\xfd\xfd", b"\xfa\xff", b"\xff\xff\xff\xff"))
        elif op == 5 and len(data) > 6:
            j = rng.randrange(len(data) - 1)
            data[j : j + 2] = rng.choice((b"\xff\xff", b"\x00\x00", b"\xff\x7f"))  # LEN / counts at extremes
        else:
            data = bytearray(rng.randrange(256) for _ in range(rng.randrange(0, 64)))
    return bytes(data)


def _dxl_seeds() -> list[bytes]:
    entries = [FastReplyEntry(i, 0, bytes(10)) for i in IDS]
    return [
        protocol.build_status(11, 0, bytes((0x2E,))),
        protocol.build_status(21, 0x80, bytes(10)),
        protocol.build_status(12, 0, b"\xff\xff\xfd\x00\x01"),
        protocol.build_fast_read_reply(entries),
        protocol.build_instruction(21, 0x03, b"\x74\x00\xff\xff\xfd\xff"),
    ]


def _xbus_seeds() -> list[bytes]:
    sample = MtData2(1234, 98765, (0.9, 0.1, -0.2, 0.3), (0.1, -0.2, 9.8), (0.01, 0.02, -0.03), (1e-3, 2e-3, 3e-3), 3)
    return [
        build_frame(0x36, mtdata2.encode(sample, STANDARD_XDIS)),
        build_frame(0x31, b""),
        build_frame(0x3F, b"\x04"),
    ]


def _command_seeds() -> list[bytes]:
    return [
        json.dumps({"lin": 0.2, "yaw": -0.5}).encode(),
        json.dumps({"shape": "rover"}).encode(),
        json.dumps({"tendon": [1.0, 1.1]}).encode(),
        json.dumps({"motor": "wheel.front_left"}).encode(),
        b'{"lin": ' + b"9" * 400 + b', "yaw": 0}',
        b"[" * 3000,
    ]


def _dxl_stream(data: bytes) -> None:
    parser = PacketParser()
    for i in range(0, len(data), 7):  # in pieces, as reads return them
        parser.feed(data[i : i + 7])
    parser.expire()


def _dxl_frame(data: bytes) -> None:
    with contextlib.suppress(FrameError):
        protocol.decode_packet(data)
    protocol.parse_fast_sync_reply(list(data), list(IDS), 10, check_segment_crcs=True)


def _xbus(data: bytes) -> None:
    parser = XbusParser()
    for frame in parser.feed(data):
        with contextlib.suppress(FrameError):
            mtdata2.decode(frame.payload)
    with contextlib.suppress(FrameError):
        mtdata2.decode(data[4:])


def _command(parser: Callable[[bytes], object]) -> Callable[[bytes], None]:
    def run(data: bytes) -> None:
        with contextlib.suppress(CommandRejected):
            parse(parser, data)

    return run


def _fuzz(name: str, target: Callable[[bytes], None], seeds: list[bytes], n: int = N) -> dict[str, object]:
    rng = random.Random(f"{SEED}-{name}")
    escaped: dict[str, int] = {}
    started = time.perf_counter()
    for _ in range(n):
        data = _mutate(rng, rng.choice(seeds))
        try:
            target(data)
        except Exception as exc:  # the one thing measured: what the parser's contract does not allow
            escaped[type(exc).__name__] = escaped.get(type(exc).__name__, 0) + 1
    elapsed = time.perf_counter() - started
    return {
        "parser": name,
        "inputs": n,
        "escaped": sum(escaped.values()),
        "escaped by type": ", ".join(f"{k} {v}" for k, v in sorted(escaped.items())) or "none",
        "µs/input": elapsed / n * 1e6,
    }


def run(n: int = N) -> list[dict[str, object]]:
    dxl, xbus, commands = _dxl_seeds(), _xbus_seeds(), _command_seeds()
    return [
        _fuzz("Protocol 2.0 stream (PacketParser.feed)", _dxl_stream, dxl, n),
        _fuzz("Protocol 2.0 frames (decode_packet, parse_fast_sync_reply)", _dxl_frame, dxl, n),
        _fuzz("Xbus stream and MTData2 (XbusParser.feed, mtdata2.decode)", _xbus, xbus, n),
        _fuzz("cmd/vel (parse_velocity)", _command(parse_velocity), commands, n),
        _fuzz("cmd/morph (parse_morph)", _command(parse_morph), commands, n),
        _fuzz("cmd/reboot (parse_reboot)", _command(parse_reboot), commands, n),
    ]


if __name__ == "__main__":
    from benchmarks.__main__ import table

    print(table(run()))
