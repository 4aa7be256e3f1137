"""The daemon's tick, per stage: ``goatd run`` in its own process against ``goatd sim`` in another, as on the robot.

For each setup (20 Hz, the default; 100 Hz; 200 Hz on the default 1 Mbit/s bus and on a 4 Mbit/s one, the latter
also with its reads started 1.5 ms ahead of the deadline, ``daemon.read_ahead_s``) and each scheduling (normal,
and SCHED_FIFO where this machine grants it), one daemon drives the simulated robot (yaw ±0.5 rad/s, then
0.1 m/s, in turns) for ``MEASURE_S`` after a warm-up; the simulator's motor emulator paces its bytes at the same
baud rate. Every ``state`` message carries the previous tick's stage times (``timing``: the tick's wait for the
bus read, the read itself from its start, estimator step, control, publishing, the whole tick, and the tick's
lateness against its absolute deadline); the figures below are their median and p99 over the measured window,
from the messages this process received over loopback Zenoh. Overruns are the daemon's own count (``diag``'s
``loop.overruns``) over the window. CPU is the daemon process's user + system time over the window, as a share of
one core, and the same per thread by the names the daemon gives its own (the loop, ``goatd-bus``, ``goatd-imu``,
``goatd-monitor``) and zenoh's. Side by side, in the same window, an empty asyncio absolute-deadline loop at the
same rate runs in a third process: its lateness is this machine's own scheduling noise, and the ratio says how
much of the daemon's lateness is the daemon's.

``python -m benchmarks.daemon --hold SECONDS --rate HZ --baud BIT_S [--read-ahead S] [--priority N]`` measures one
setup for as long as asked (the README's 10-minute hold at 200 Hz).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import orjson
import zenoh

from bench.sim.rig import Operator, Simulator, daemon, simulator
from benchmarks.cpu import cpu_s, threads_cpu_s
from goatd.daemon.clock import SystemClock
from goatd.zenoh_session import key

SETUPS = (
    (20.0, 1_000_000, 0.0),
    (100.0, 1_000_000, 0.0),
    (200.0, 1_000_000, 0.0),
    (200.0, 4_000_000, 0.0),
    (200.0, 4_000_000, 0.0015),
)
"""(control rate Hz, motor bus bit/s, daemon.read_ahead_s)."""
PRIORITIES = (0, 20)
WARM_UP_S = 3.0
MEASURE_S = 20.0
STAGES = ("bus", "read", "policy", "control", "publish", "tick", "lateness")


def _share_by_thread(before: dict[str, float], after: dict[str, float], wall_s: float, shown: int = 6) -> str:
    """The busiest threads over a window, % of a core each, the rest summed."""
    shares = sorted(((100.0 * (t - before.get(n, 0.0)) / wall_s, n) for n, t in after.items()), reverse=True)
    parts = [f"{name} {share:.1f}" for share, name in shares[:shown]]
    rest = sum(share for share, _ in shares[shown:])
    return ", ".join(parts + ([f"other {rest:.1f}"] if len(shares) > shown else []))


def _empty_loop(rate_hz: float, seconds: float) -> dict[str, float]:
    """Lateness of an asyncio loop that does nothing but wait for absolute deadlines, with the daemon's own wait
    (goatd.daemon.clock.SystemClock); ``overruns``: deadlines it woke for after the next one had passed."""
    clock = SystemClock()

    async def body() -> list[float]:
        never = asyncio.get_running_loop().create_future()
        period = 1.0 / rate_hz
        t0 = clock.monotonic()
        late = []
        for k in range(round(seconds * rate_hz)):
            await clock.sleep_until(t0 + k * period, never)
            late.append(clock.monotonic() - (t0 + k * period))
        return late

    late = np.asarray(asyncio.run(body()))
    return {
        "p50": float(np.percentile(late, 50)),
        "p99": float(np.percentile(late, 99)),
        "max": float(late.max()),
        "overruns": int((late > 1.0 / rate_hz).sum()),
    }


COMMANDS = ((0.0, 0.5), (0.0, -0.5), (0.1, 0.0))
"""Yaw ±0.5 rad/s, then 0.1 m/s, ``COMMAND_S`` each, in turns."""
COMMAND_S = 3.0


def drive(elapsed_s: float) -> tuple[float, float]:
    return COMMANDS[int(elapsed_s / COMMAND_S) % len(COMMANDS)]


Setup = tuple[float, int, float]


def _one(tmp: Path, sim: Simulator, setup: Setup, *, priority: int, seconds: float) -> dict[str, object]:
    # motors.read_budget_s is left to the daemon, which caps it at most of the period (30 ms at 20 Hz, 4 at 200).
    rate_hz, baudrate, ahead_s = setup
    config = (
        f"control: {{rate_hz: {rate_hz}}}\ndaemon: {{realtime_priority: {priority}, read_ahead_s: {ahead_s}}}\n"
        f"motors: {{baudrate: {baudrate}}}\n"
    )
    timings: list[dict[str, float]] = []
    measuring = False

    def on_state(sample: zenoh.Sample) -> None:
        # Only the timing is kept (list.append is atomic): a 10-minute hold at 200 Hz is 120 000 states.
        if measuring:
            # orjson: at 200 Hz this process's parsing shares the two cores with the daemon being measured.
            timing = orjson.loads(sample.payload.to_bytes()).get("timing")
            if timing:
                timings.append(timing)

    with (
        daemon(tmp, sim, config, topics=("state", "diag"), keep=1000) as run,
        Operator(run.session, sim.robot, script=drive),
    ):
        subscriber = run.session.declare_subscriber(key(sim.robot, "state"), on_state)
        time.sleep(WARM_UP_S)
        diag0 = run.messages.all("diag")[-1]
        measuring = True
        cpu0, threads0, wall0 = cpu_s(run.process.pid), threads_cpu_s(run.process.pid), time.monotonic()
        empty = subprocess.run(
            [sys.executable, "-m", "benchmarks.daemon", "--empty-loop", str(rate_hz), str(seconds)],
            capture_output=True,
            text=True,
            timeout=seconds + 30.0,
            check=True,
        )
        cpu1, threads1, wall1 = cpu_s(run.process.pid), threads_cpu_s(run.process.pid), time.monotonic()
        measuring = False
        # The diag after the window: the daemon's own overrun count, every tick included.
        diag1 = run.messages.wait_for("diag", lambda d: d["t"] > diag0["t"] + seconds, timeout_s=5.0)
        subscriber.undeclare()  # type: ignore[no-untyped-call]
    baseline = json.loads(empty.stdout)
    ahead = f", read {ahead_s * 1e3:g} ms ahead" if ahead_s else ""
    row: dict[str, object] = {
        "setup": f"{rate_hz:g} Hz, {baudrate / 1e6:g} Mbit/s{ahead}, {diag1.get('scheduling', '?').split(' (')[0]}",
        "ticks": diag1["loop"]["ticks"] - diag0["loop"]["ticks"],
        "states received": len(timings),
    }
    p99_ms: dict[str, float] = {}
    for stage in STAGES:
        values = np.asarray([t[stage] for t in timings if t.get(stage) is not None]) * 1e3  # read: None if failed
        row[f"{stage} p50 ms"] = float(np.percentile(values, 50))
        row[f"{stage} p99 ms"] = p99_ms[stage] = float(np.percentile(values, 99))
    row["empty loop lateness p50 / p99 ms"] = f"{baseline['p50'] * 1e3:.2f} / {baseline['p99'] * 1e3:.2f}"
    row["lateness p99 / empty loop's"] = p99_ms["lateness"] / (baseline["p99"] * 1e3)
    row["tick p99 / period"] = p99_ms["tick"] / (1e3 / rate_hz)
    row["overruns"] = diag1["loop"]["overruns"] - diag0["loop"]["overruns"]
    row["empty loop: overruns, max lateness ms"] = f"{baseline['overruns']}, {baseline['max'] * 1e3:.1f}"
    row["CPU % of a core"] = 100.0 * (cpu1 - cpu0) / (wall1 - wall0)
    row["CPU by thread, % of a core"] = _share_by_thread(threads0, threads1, wall1 - wall0)
    frames = diag1["imu"]["frames"] - diag0["imu"]["frames"]
    row["IMU reads per frame"] = (diag1["imu"].get("reads", 0) - diag0["imu"].get("reads", 0)) / max(1, frames)
    return row


def measure(
    setups: tuple[Setup, ...], priorities: tuple[int, ...], seconds: float, *, sim_args: tuple[str, ...] = ()
) -> list[dict[str, object]]:
    """Each setup at each priority; ``sim_args``: more ``goatd sim`` arguments (the IMU adapter's pieces)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for baudrate in sorted({setup[1] for setup in setups}):
            with simulator(tmp, "bench", *sim_args, config_yaml=f"motors: {{baudrate: {baudrate}}}\n") as sim:
                for setup in setups:
                    if setup[1] == baudrate:
                        for priority in priorities:
                            rows.append(_one(tmp, sim, setup, priority=priority, seconds=seconds))
    # One row per figure reads better than a table 20 columns wide.
    return [{"figure": key, **{str(r["setup"]): r[key] for r in rows}} for key in rows[0] if key != "setup"]


def run() -> list[dict[str, object]]:
    return measure(SETUPS, PRIORITIES, MEASURE_S)


def main(argv: list[str], table: Callable[[list[dict[str, object]]], str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.daemon")
    parser.add_argument("--empty-loop", nargs=2, type=float, metavar=("RATE_HZ", "SECONDS"))
    parser.add_argument("--hold", type=float, metavar="SECONDS", help="one setup measured this long")
    parser.add_argument("--rate", type=float, default=200.0, metavar="HZ", help="--hold's control rate (200)")
    parser.add_argument("--baud", type=int, default=4_000_000, metavar="BIT_S", help="--hold's bus rate (4000000)")
    parser.add_argument("--read-ahead", type=float, default=0.0, metavar="S", help="--hold's daemon.read_ahead_s (0)")
    parser.add_argument(
        "--priority", type=int, default=0, metavar="N", help="--hold's daemon.realtime_priority (0: normal)"
    )
    parser.add_argument(
        "--imu-pieces-ms",
        type=float,
        metavar="MS",
        help="--hold's IMU frames handed over in an adapter's pieces (goatd sim --imu-adapter-latency-ms)",
    )
    args = parser.parse_args(argv)
    if args.empty_loop:  # the side-by-side baseline, in its own process
        print(json.dumps(_empty_loop(*args.empty_loop)))
    elif args.hold:
        pieces = () if args.imu_pieces_ms is None else ("--imu-adapter-latency-ms", str(args.imu_pieces_ms))
        setup = ((args.rate, args.baud, args.read_ahead),)
        print(table(measure(setup, (args.priority,), args.hold, sim_args=pieces)))
    else:
        print(table(run()))
    return 0


if __name__ == "__main__":
    from benchmarks.__main__ import table

    sys.exit(main(sys.argv[1:], table))
