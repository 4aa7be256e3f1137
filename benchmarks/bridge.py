"""What the bridge costs the daemon: ``goatd run`` at 100 Hz on ``goatd sim``, measured in windows without and
with ``goatd bridge`` running beside it (its own process at the unit's Nice=10, Foxglove server on, every ROS 2
topic subscribed by a peer in this process so that the bridge really publishes), alternating without / with /
without, in one run.

Per window: the daemon's lateness and tick time (median and p99, from ``state.timing``), overruns (ticks whose
work ran past the next deadline), the daemon's CPU and, with the bridge, the bridge's CPU (user + system, share of
one core) and the ROS messages this process received from it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from bench.sim.rig import Daemon, Operator, daemon, simulator, write_config
from benchmarks.cpu import cpu_s
from benchmarks.daemon import drive
from goatd.zenoh_session import ZenohSettings, free_loopback_port, open_session

RATE_HZ = 100.0
PRIORITY = 20
WARM_UP_S = 3.0
MEASURE_S = 20.0
BRIDGE_NICE = 10
"""As systemd/goatd-bridge.service runs it (Nice=10)."""
BRIDGE_START_S = 8.0
"""Python, rosbags' typestore and the Foxglove server: the bridge's start, before a window opens."""


def _window(run: Daemon, seconds: float) -> dict[str, float]:
    first = run.messages.all("state")[-1]["seq"]
    cpu0, wall0 = cpu_s(run.process.pid), time.monotonic()
    time.sleep(seconds)
    cpu1, wall1 = cpu_s(run.process.pid), time.monotonic()
    timings = [s["timing"] for s in run.messages.all("state") if s["seq"] > first + 1 and s.get("timing")]
    late = np.asarray([t["lateness"] for t in timings]) * 1e3
    tick = np.asarray([t["tick"] for t in timings]) * 1e3
    return {
        "ticks seen": len(timings),
        "lateness p50 ms": float(np.percentile(late, 50)),
        "lateness p99 ms": float(np.percentile(late, 99)),
        "tick p99 ms": float(np.percentile(tick, 99)),
        "overruns": sum(1 for t in timings if t["tick"] + t["lateness"] > 1.0 / RATE_HZ),
        "daemon CPU % of a core": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
    }


def run() -> list[dict[str, object]]:
    columns: list[tuple[str, dict[str, float]]] = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        config = f"control: {{rate_hz: {RATE_HZ}}}\ndaemon: {{realtime_priority: {PRIORITY}}}\n"
        with (
            simulator(tmp, "bench") as sim,
            daemon(tmp, sim, config, topics=("state",), keep=5000) as run,
            Operator(run.session, sim.robot, script=drive),
        ):
            time.sleep(WARM_UP_S)
            columns.append(("without", _window(run, MEASURE_S)))
            columns.append(("with the bridge", _with_bridge(tmp, run)))
            columns.append(("without, again", _window(run, MEASURE_S)))
    rows: list[dict[str, object]] = [
        {"figure": key, **{name: figures.get(key, "") for name, figures in columns}} for key in columns[1][1]
    ]
    base = np.mean([columns[0][1]["lateness p99 ms"], columns[2][1]["lateness p99 ms"]])
    rows.append(
        {
            "figure": "lateness p99 / the two windows' without",
            "with the bridge": float(columns[1][1]["lateness p99 ms"] / base),
        }
    )
    return rows


def _with_bridge(tmp: Path, run: Daemon) -> dict[str, float]:
    ros_port = free_loopback_port()
    bridge_yaml = f"bridge: {{ros_connect: [], ros_listen: ['tcp/127.0.0.1:{ros_port}'], foxglove_port: 0}}\n"
    config = write_config(tmp / "bridge.yaml", run.robot, connect=(run.port,), extra=bridge_yaml)
    received = [0]
    with subprocess.Popen(
        [sys.executable, "-m", "goatd", "bridge", "--config", str(config)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=lambda: os.nice(BRIDGE_NICE),  # noqa: PLW1509 -- os.nice only: safe before exec
    ) as bridge:
        ros = open_session(
            ZenohSettings(connect=(f"tcp/127.0.0.1:{ros_port}",), listen=("tcp/127.0.0.1:0",), multicast_scouting=False)
        )
        try:

            def count(_: zenoh.Sample) -> None:
                received[0] += 1

            subscriber = ros.declare_subscriber("0/**", count)
            time.sleep(BRIDGE_START_S)
            before, cpu0, wall0 = received[0], cpu_s(bridge.pid), time.monotonic()
            figures = _window(run, MEASURE_S)
            figures["bridge CPU % of a core"] = 100.0 * (cpu_s(bridge.pid) - cpu0) / (time.monotonic() - wall0)
            figures["ROS messages received /s"] = (received[0] - before) / (time.monotonic() - wall0)
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        finally:
            ros.close()  # type: ignore[no-untyped-call]
            bridge.terminate()
            bridge.wait(timeout=15)
    return figures
