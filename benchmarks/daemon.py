"""The daemon's tick, per stage: ``goatd run`` in its own process against ``goatd sim`` in another, as on the robot.

For each control rate (20 Hz, the default, and 100 Hz) and each scheduling (normal, and SCHED_FIFO where this
machine grants it), one daemon drives the simulated robot (yaw ±0.5 rad/s, then 0.1 m/s, in turns) for
``MEASURE_S`` after a warm-up. Every ``state`` message carries the previous tick's stage times
(``timing``: bus read, estimator step, control, publishing, the whole tick, and the tick's lateness against its
absolute deadline); the figures below are their median and p99 over the measured window, from the messages this
process received over loopback Zenoh. CPU is the daemon process's user + system time over the window, as a share
of one core. Side by side, in the same window, an empty asyncio absolute-deadline loop at the same rate runs in
a third process: its lateness is this machine's own scheduling noise, and the ratio says how much of the
daemon's lateness is the daemon's.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.sim.rig import Operator, Simulator, daemon, simulator

RATES_HZ = (20.0, 100.0)
PRIORITIES = (0, 20)
WARM_UP_S = 3.0
MEASURE_S = 20.0
STAGES = ("bus", "policy", "control", "publish", "tick", "lateness")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    utime, stime = int(fields[11]), int(fields[12])
    return (utime + stime) / os.sysconf("SC_CLK_TCK")


def _empty_loop(rate_hz: float, seconds: float) -> dict[str, float]:
    """Lateness of an asyncio loop that does nothing but wait for absolute deadlines, as the daemon's does."""

    async def body() -> list[float]:
        loop = asyncio.get_running_loop()
        period = 1.0 / rate_hz
        t0 = loop.time()
        late = []
        for k in range(round(seconds * rate_hz)):
            delay = t0 + k * period - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            late.append(loop.time() - (t0 + k * period))
        return late

    late = np.asarray(asyncio.run(body()))
    return {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99))}


COMMANDS = ((0.0, 0.5), (0.0, -0.5), (0.1, 0.0))
"""Yaw ±0.5 rad/s, then 0.1 m/s, ``COMMAND_S`` each, in turns."""
COMMAND_S = 3.0


def drive(elapsed_s: float) -> tuple[float, float]:
    return COMMANDS[int(elapsed_s / COMMAND_S) % len(COMMANDS)]


def _one(tmp: Path, sim: Simulator, rate_hz: float, priority: int) -> dict[str, object]:
    config = f"control: {{rate_hz: {rate_hz}}}\ndaemon: {{realtime_priority: {priority}}}\n"
    with daemon(tmp, sim, config, topics=("state", "diag")) as run, Operator(run.session, sim.robot, script=drive):
        time.sleep(WARM_UP_S)
        first_seq = run.messages.all("state")[-1]["seq"]
        cpu0, wall0 = cpu_s(run.process.pid), time.monotonic()
        empty = subprocess.run(
            [sys.executable, "-m", "benchmarks.daemon", "--empty-loop", str(rate_hz), str(MEASURE_S)],
            capture_output=True,
            text=True,
            timeout=MEASURE_S + 30.0,
            check=True,
        )
        cpu1, wall1 = cpu_s(run.process.pid), time.monotonic()
        window = [s for s in run.messages.all("state") if s["seq"] > first_seq + 1]
        diags = run.messages.all("diag")
    diag = diags[-1] if diags else {}
    timings = [s["timing"] for s in window if s.get("timing")]
    ticks = window[-1]["seq"] - window[0]["seq"] + 1 if window else 0
    baseline = json.loads(empty.stdout)
    row: dict[str, object] = {
        "rate Hz": rate_hz,
        "scheduling": diag.get("scheduling", "?").split(" (")[0],
        "ticks": ticks,
        "states received": len(window),
    }
    p99_ms: dict[str, float] = {}
    for stage in STAGES:
        values = np.asarray([t[stage] for t in timings]) * 1e3
        row[f"{stage} p50 ms"] = float(np.percentile(values, 50))
        row[f"{stage} p99 ms"] = p99_ms[stage] = float(np.percentile(values, 99))
    row["empty loop lateness p50 / p99 ms"] = f"{baseline['p50'] * 1e3:.2f} / {baseline['p99'] * 1e3:.2f}"
    row["lateness p99 / empty loop's"] = p99_ms["lateness"] / (baseline["p99"] * 1e3)
    row["tick p99 / period"] = p99_ms["tick"] / (1e3 / rate_hz)
    row["overruns"] = sum(1 for t in timings if t["tick"] + t["lateness"] > 1.0 / rate_hz)
    row["CPU % of a core"] = 100.0 * (cpu1 - cpu0) / (wall1 - wall0)
    return row


def run() -> list[dict[str, object]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        with simulator(tmp, "bench") as sim:
            for rate_hz in RATES_HZ:
                for priority in PRIORITIES:
                    rows.append(_one(tmp, sim, rate_hz, priority))
    # One row per figure reads better than a table 20 columns wide.
    return [
        {"figure": key, **{f"{r['rate Hz']:g} Hz, {r['scheduling']}": r[key] for r in rows}}
        for key in rows[0]
        if key not in ("rate Hz", "scheduling")
    ]


def main(argv: list[str], table: Callable[[list[dict[str, object]]], str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.daemon")
    parser.add_argument("--empty-loop", nargs=2, type=float, metavar=("RATE_HZ", "SECONDS"))
    args = parser.parse_args(argv)
    if args.empty_loop:  # the side-by-side baseline, in its own process
        print(json.dumps(_empty_loop(*args.empty_loop)))
    else:
        print(table(run()))
    return 0


if __name__ == "__main__":
    from benchmarks.__main__ import table

    sys.exit(main(sys.argv[1:], table))
