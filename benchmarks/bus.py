"""One control-tick bus cycle (read all 6 motors + Sync Write of 4 wheel goals) through DynamixelBus, at 1 Mbit/s (the
default) and 4 Mbit/s (the fastest rate dynamixel-sdk accepts; XM430 and U2D2 both support it).

The emulator (`goatd fake motors`) runs in a subprocess, so the CPU time measured is the driver's alone (SDK,
pyserial, our code). The stock dynamixel-sdk PortHandler and goatd's LowLatencyPortHandler are measured side by
side in one run, next to the wire-time floor computed from the packets' byte counts. The pty paces
only the emulator's replies and adds no USB latency, so wall time can undercut the floor here and grows by up to
a latency-timer period on the robot; the CPU time is the point: the stock handler spins while it waits.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

from dynamixel_sdk import PortHandler

from drivers.dynamixel.bus import DynamixelBus
from drivers.dynamixel.control_table import PRESENT_BLOCK_SIZE, REGISTERS
from drivers.dynamixel.protocol import FAST_REPLY_HEAD, FAST_SEGMENT_OVERHEAD, INSTRUCTION_PACKET_OVERHEAD
from drivers.dynamixel.settings import MotorsSettings
from drivers.fake.process import fake_in_subprocess
from drivers.wire import wire_time_s

BAUDRATES = (1_000_000, 4_000_000)
BAUDRATE = BAUDRATES[0]
CYCLES = 500
WARMUP_CYCLES = 20
MOTORS = 6
WHEELS = 4
VELOCITIES = (0.1, 0.1, 0.1, 0.1)

_SYNC_PARAMS = 4
"""Start address and data length, in front of every sync instruction's per-motor part."""
READ_BUDGET_S = 0.1
"""Generous: a benchmark measures cycles, it should not die on the rare lost reply of a noisy machine."""


def wire_floor_s(baudrate: int = BAUDRATE) -> float:
    """Seconds the bytes of one cycle occupy the wire: Fast Sync Read request and reply, then the Sync Write."""
    request = INSTRUCTION_PACKET_OVERHEAD + _SYNC_PARAMS + MOTORS
    reply = FAST_REPLY_HEAD + MOTORS * (PRESENT_BLOCK_SIZE + FAST_SEGMENT_OVERHEAD)
    sync_write = INSTRUCTION_PACKET_OVERHEAD + _SYNC_PARAMS + WHEELS * (1 + REGISTERS["goal_velocity"].size)
    return wire_time_s(request + reply + sync_write, baudrate)


BLOCK_CYCLES = 25
"""Cycles per turn: the two handlers take turns so that machine noise falls on both alike."""


@dataclass
class _Samples:
    walls_s: list[float] = field(default_factory=list)
    cpus_s: list[float] = field(default_factory=list)


def _cycle(bus: DynamixelBus, samples: _Samples) -> None:
    wall0, cpu0 = time.perf_counter(), time.process_time()
    bus.read()
    bus.write_wheels(VELOCITIES)
    samples.walls_s.append(time.perf_counter() - wall0)
    samples.cpus_s.append(time.process_time() - cpu0)


def run(cycles: int = CYCLES) -> list[dict[str, object]]:
    return [row for baudrate in BAUDRATES for row in _at(baudrate, cycles)]


def _at(baudrate: int, cycles: int) -> list[dict[str, object]]:
    handlers: list[tuple[str, Callable[[str], Any] | None]] = [
        ("dynamixel-sdk PortHandler (stock)", PortHandler),
        ("goatd LowLatencyPortHandler", None),
    ]
    with ExitStack() as stack:
        # One emulator process per handler, so the two buses never share a port or a reply queue.
        buses = []
        for _name, factory in handlers:
            fake = stack.enter_context(fake_in_subprocess("motors", "--baud", str(baudrate)))
            settings = dataclasses.replace(
                MotorsSettings(), port=fake.path, baudrate=baudrate, read_budget_s=READ_BUDGET_S, bus_watchdog_s=2.54
            )  # the longest watchdog: one bus waits idle while the other is brought up
            buses.append(stack.enter_context(DynamixelBus(settings, port_handler_factory=factory)))
        samples = [_Samples() for _ in handlers]
        for bus in buses:
            for _ in range(WARMUP_CYCLES):
                bus.read()
                bus.write_wheels(VELOCITIES)
        for _ in range(max(1, cycles // BLOCK_CYCLES)):
            for bus, sample in zip(buses, samples, strict=True):
                for _ in range(BLOCK_CYCLES):
                    _cycle(bus, sample)
        retries = [bus.counters.retries for bus in buses]
    floor_ms = _ms(wire_floor_s(baudrate))
    rows: list[dict[str, object]] = []
    for (name, _factory), sample, retry_count in zip(handlers, samples, retries, strict=True):
        wall_ms = _ms(_quantile(sample.walls_s, 0.5))
        rows.append(
            {
                "bit/s": f"{baudrate / 1e6:g} M",
                "port handler": name,
                "cycles": len(sample.walls_s),
                "wire floor ms": floor_ms,
                "wall median ms": wall_ms,
                "wall median / floor": f"{wall_ms / floor_ms:.2f}×",
                "wall p99 ms": _ms(_quantile(sample.walls_s, 0.99)),
                "CPU median ms": _ms(_quantile(sample.cpus_s, 0.5)),
                "CPU p99 ms": _ms(_quantile(sample.cpus_s, 0.99)),
                "CPU / wall": sum(sample.cpus_s) / sum(sample.walls_s),
                "retries": retry_count,
            }
        )
    stock_cpu_s, ours_cpu_s = (_quantile(sample.cpus_s, 0.5) for sample in samples)
    rows[0]["CPU saved vs stock"] = "-"
    rows[1]["CPU saved vs stock"] = f"{1 - ours_cpu_s / stock_cpu_s:.0%}"
    return rows


def _quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def _ms(seconds: float) -> float:
    return seconds * 1000.0


if __name__ == "__main__":
    from benchmarks.__main__ import table

    print((__doc__ or "").strip() + "\n")
    print(
        f"Emulators: `goatd fake motors` subprocesses at {BAUDRATES} bit/s; {CYCLES} cycles per handler, interleaved.\n"
    )
    print(table(run()))
