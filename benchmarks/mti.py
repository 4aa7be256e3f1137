"""Cost of turning MTi bytes into a sample: Xbus stream parsing plus MTData2 decoding, per frame; and the real
reader thread (drivers.xsens.mti) against the emulator at the robot's 115200 bit/s and 100 Hz, with each frame
handed over whole (what the emulator does by default) and in the 1 ms pieces of an FTDI adapter's latency timer,
with the reader sleeping out a begun frame's rest on the wire and without (reading each piece as it comes).

``run()`` returns one row per case; ``python -m benchmarks.mti`` prints them as a Markdown table.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from unittest import mock

from benchmarks.cpu import threads_cpu_s
from drivers.fake.mti import FakeMti
from drivers.wire import wire_time_s
from drivers.xsens import mtdata2
from drivers.xsens import mti as mti_driver
from drivers.xsens.mtdata2 import STANDARD_XDIS, MtData2
from drivers.xsens.settings import ImuSettings
from drivers.xsens.xbus import XbusParser, build_frame

EXAMPLE_73 = bytes.fromhex(
    "FA FF 36 44 10 20 02 00 01 10 60 04 00 00 27 10 20 10 10 3F 80 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
    " 40 20 0C 00 00 00 00 00 00 00 00 41 1C F5 C3 80 20 0C 00 00 00 00 00 00 00 00 00 00 00 00 E0 20 04 00 00"
    " 00 03 76"
)
"""The reference's level-and-still frame."""
FULL_FRAME = build_frame(
    0x36,
    mtdata2.encode(
        MtData2(1234, 98765, (0.9, 0.1, -0.2, 0.3), (0.1, -0.2, 9.8), (0.01, 0.02, -0.03), (0.001, 0.002, 0.003), 3),
        STANDARD_XDIS,
    ),
)
"""What the driver configures: all seven items (88 bytes)."""

WARMUP = 2_000
N = 20_000


def _time_ns(step: Callable[[], object], n: int = N) -> list[int]:
    for _ in range(WARMUP):
        step()
    clock = time.perf_counter_ns
    samples = []
    for _ in range(n):
        t0 = clock()
        step()
        samples.append(clock() - t0)
    return samples


WIRE_BAUDRATES = (115200, 460800)
"""The default link and the fastest the 400 Hz output needs."""


def _row(name: str, samples_ns: list[int], frame_bytes: int) -> dict[str, object]:
    ordered = sorted(samples_ns)
    median_us = ordered[len(ordered) // 2] / 1000
    row: dict[str, object] = {
        "name": name,
        "median_us": round(median_us, 2),
        "p99_us": round(ordered[int(len(ordered) * 0.99)] / 1000, 2),
        "n": len(ordered),
    }
    for baudrate in WIRE_BAUDRATES:
        # The floor a frame cannot beat: its bytes on the wire. Parsing must be a small fraction of it.
        wire_us = wire_time_s(frame_bytes, baudrate) * 1e6
        row[f"wire_us@{baudrate}"] = round(wire_us, 1)
    row["parse/wire@460800"] = f"{median_us / (wire_time_s(frame_bytes, WIRE_BAUDRATES[-1]) * 1e6):.1%}"
    return row


def _parse_and_decode(frame: bytes) -> Callable[[], object]:
    parser = XbusParser()

    def step() -> object:
        return [mtdata2.decode(f.payload) for f in parser.feed(frame)]

    return step


def _parse_only(frame: bytes) -> Callable[[], object]:
    parser = XbusParser()
    return lambda: parser.feed(frame)


def _decode_only(frame: bytes) -> Callable[[], object]:
    payload = frame[4:-1]
    return lambda: mtdata2.decode(payload)


def _in_two_reads(frame: bytes) -> Callable[[], object]:
    # A read that brings part of a frame, then the rest: common at low baud rates.
    parser = XbusParser()
    halves = (frame[:40], frame[40:])
    return lambda: [mtdata2.decode(f.payload) for half in halves for f in parser.feed(half)]


READER_BAUD = 115200
READER_RATE_HZ = 100
READER_S = 10.0
"""Per case: the thread's CPU comes from /proc in clock ticks (10 ms), so 1 % of a core is ten of them."""


def _reader(adapter_latency_s: float | None, *, wait: bool) -> dict[str, object]:
    """The reader thread's wake-ups per frame and CPU over READER_S."""
    pieces = "whole frames" if adapter_latency_s is None else f"{adapter_latency_s * 1e3:g} ms pieces"
    rest = "the rest of a frame slept out" if wait else "each piece read as it comes"
    with (
        mock.patch.object(mti_driver, "MIN_WAIT_S", mti_driver.MIN_WAIT_S if wait else math.inf),
        FakeMti(baudrate=READER_BAUD, rate_hz=READER_RATE_HZ, seed=1, adapter_latency_s=adapter_latency_s) as fake,
        mti_driver.XsensMti(ImuSettings(port=fake.path, baudrate=READER_BAUD, rate_hz=READER_RATE_HZ)) as imu,
    ):
        end = time.monotonic() + 5.0
        while imu.stats().frames < 20 and time.monotonic() < end:
            time.sleep(0.05)
        before, cpu_before, t_before = imu.stats(), threads_cpu_s(os.getpid()), time.monotonic()
        time.sleep(READER_S)
        after, cpu_after, t_after = imu.stats(), threads_cpu_s(os.getpid()), time.monotonic()
    frames = after.frames - before.frames
    reader_s = cpu_after.get("goatd-imu", 0.0) - cpu_before.get("goatd-imu", 0.0)
    return {
        "name": f"mti reader at {READER_BAUD} bit/s, {READER_RATE_HZ} Hz: {pieces}, {rest}",
        "reads per frame": round((after.reads - before.reads) / max(1, frames), 2),
        "reader thread, % of a core": round(100.0 * reader_s / (t_after - t_before), 2),
        "frames": frames,
        "counter gaps": after.counter_gaps,
    }


def reader_rows() -> list[dict[str, object]]:
    return [
        _reader(None, wait=True),
        _reader(0.001, wait=False),
        _reader(0.001, wait=True),
    ]


def run() -> list[dict[str, object]]:
    return decode_rows() + reader_rows()


def decode_rows() -> list[dict[str, object]]:
    rows = []
    for frame, label in ((EXAMPLE_73, "reference frame"), (FULL_FRAME, "full frame")):
        size = f"{len(frame)}-byte {label}"
        rows.append(_row(f"mti parse+decode, {size}", _time_ns(_parse_and_decode(frame)), len(frame)))
        rows.append(_row(f"mti xbus parse only, {size}", _time_ns(_parse_only(frame)), len(frame)))
        rows.append(_row(f"mti mtdata2 decode only, {size}", _time_ns(_decode_only(frame)), len(frame)))
    two_reads = _time_ns(_in_two_reads(FULL_FRAME))
    rows.append(_row(f"mti parse+decode, {len(FULL_FRAME)}-byte frame in two reads", two_reads, len(FULL_FRAME)))
    return rows


if __name__ == "__main__":
    from benchmarks.__main__ import table

    print(table(run()))
