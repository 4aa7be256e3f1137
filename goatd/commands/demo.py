"""``goatd demo`` (what ``make run`` runs): the simulated robot, the daemon, and a live view, no hardware needed.

Three processes, as on the robot and its operator's laptop: ``goatd sim`` (the MuJoCo GOAT behind the emulated
XM430-W350 bus and MTi on pseudo-terminals), ``goatd run`` (the daemon, with the shipped estimator, on those
ptys), and this one, which plays a scripted drive-and-morph session as an operator would (``cmd/vel`` every
0.1 s, ``cmd/morph`` on each change of shape) and shows what the daemon publishes on ``state``. The three talk
Zenoh over loopback only, on free ports written into temporary configs. Ctrl-C (or ``--seconds``) stops the
session, then the daemon (wheels to zero, wheel torque off), then the simulator.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import queue
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import FrameType
from typing import Any

# (start s, forward m/s, yaw rad/s, shape): a loop of what the robot does in the lab. The rover is the driving
# shape and the circle the turning one (paper §I); each morph gets time to finish before the next drive.
SCRIPT: tuple[tuple[float, float, float, str], ...] = (
    (0.0, 0.0, 0.0, "rover"),
    (8.0, 0.3, 0.0, "rover"),
    (12.0, -0.3, 0.0, "rover"),
    (16.0, 0.0, 0.0, "circle"),
    (24.0, 0.0, 0.6, "circle"),
    (28.0, 0.0, -0.6, "circle"),
    (32.0, 0.0, 0.0, "circle"),
)
SCRIPT_PERIOD_S = 34.0
COMMAND_PERIOD_S = 0.1
"""Velocity commands are repeated well inside the daemon's command timeout (0.5 s)."""
BRING_UP_TIMEOUT_S = 60.0
"""The daemon's first state message: Python, torch, the estimator's warm-up and the motors' bring-up."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=math.inf, help="stop after this long (default: Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    from bench.sim.process import sim_in_subprocess
    from goatd.zenoh_session import ZenohSettings, free_loopback_port, open_session

    if not args.seconds > 0:
        print("goatd demo: --seconds must be positive", file=sys.stderr)
        return 2
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Ctrl-C in a terminal reaches the children too (same process group); both exit cleanly on SIGINT.

    with tempfile.TemporaryDirectory(prefix="goatd-demo-") as tmp:
        ports = [free_loopback_port() for _ in range(3)]
        sim_cfg = _config(Path(tmp, "sim.yaml"), listen=ports[0], connect=())
        run_cfg = _config(Path(tmp, "run.yaml"), listen=ports[1], connect=(ports[0],))
        log_path = Path(tmp, "daemon.log")
        with sim_in_subprocess("--config", str(sim_cfg)) as sim:
            print(f"simulated GOAT: motor bus on {sim.motor_port}, IMU on {sim.imu_port}", flush=True)
            with log_path.open("w") as log:
                daemon = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "goatd",
                        "run",
                        "--config",
                        str(run_cfg),
                        "--motor-port",
                        sim.motor_port,
                        "--imu-port",
                        sim.imu_port,
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=log,
                )
            session = open_session(
                ZenohSettings(
                    mode="peer",
                    listen=(f"tcp/127.0.0.1:{ports[2]}",),
                    connect=(f"tcp/127.0.0.1:{ports[1]}", f"tcp/127.0.0.1:{ports[0]}"),
                    multicast_scouting=False,
                )
            )
            states: queue.Queue[dict[str, Any]] = queue.Queue(maxsize=100)
            subscriber = session.declare_subscriber("goat/demo/state", lambda sample: _put(states, sample))
            try:
                code = _session(session, states, daemon, args.seconds, lambda: stop)
            finally:
                subscriber.undeclare()  # type: ignore[no-untyped-call]
                session.close()  # type: ignore[no-untyped-call]
                code_daemon = _stop(daemon)
            if code_daemon != 0 or code != 0:
                print(f"\ngoatd demo: the daemon exited {code_daemon}; its log:", file=sys.stderr)
                print(log_path.read_text()[-4000:], file=sys.stderr)
                return 1
    print("\nstopped: wheels at zero, wheel torque off", flush=True)
    return 0


def _session(
    session: Any, states: queue.Queue[dict[str, Any]], daemon: subprocess.Popen[bytes], seconds: float, stopped: Any
) -> int:
    deadline = time.monotonic() + BRING_UP_TIMEOUT_S
    latest: dict[str, Any] | None = None
    while latest is None:
        if stopped():
            return 0
        if daemon.poll() is not None or time.monotonic() > deadline:
            print("\ngoatd demo: the daemon did not come up", file=sys.stderr)
            return 1
        try:
            latest = states.get(timeout=0.2)
        except queue.Empty:
            continue
    print("bring-up done: the daemon is publishing state at its tick", flush=True)
    t0 = time.monotonic()
    last_shown = -math.inf
    shape = None
    tick = 0
    while not stopped() and daemon.poll() is None:
        elapsed = time.monotonic() - t0
        if elapsed >= seconds:
            break
        forward, yaw, wanted = _script(elapsed % SCRIPT_PERIOD_S)
        session.put("goat/demo/cmd/vel", json.dumps({"lin": forward, "yaw": yaw}))
        if wanted != shape:
            session.put("goat/demo/cmd/morph", json.dumps({"shape": wanted}))
            shape = wanted
        while True:
            try:
                latest = states.get_nowait()
            except queue.Empty:
                break
        if time.monotonic() - last_shown >= 0.25:
            last_shown = time.monotonic()
            _show(elapsed, forward, yaw, wanted, latest)
        tick += 1
        time.sleep(max(0.0, t0 + tick * COMMAND_PERIOD_S - time.monotonic()))
    return 0 if daemon.poll() is None else 1


def _put(states: queue.Queue[dict[str, Any]], sample: Any) -> None:
    # On zenoh's thread: parse and hand over, dropping the oldest view if the display fell behind.
    try:
        message = json.loads(sample.payload.to_string())
    except ValueError:
        return
    if states.full():
        with contextlib.suppress(queue.Empty):
            states.get_nowait()
    states.put_nowait(message)


def _stop(daemon: subprocess.Popen[bytes]) -> int:
    if daemon.poll() is None:
        daemon.send_signal(signal.SIGTERM)
    try:
        return daemon.wait(timeout=10)
    except subprocess.TimeoutExpired:
        daemon.kill()
        return daemon.wait(timeout=5) or -9


def _script(t_s: float) -> tuple[float, float, str]:
    current = SCRIPT[0]
    for step in SCRIPT:
        if step[0] <= t_s:
            current = step
    return current[1], current[2], current[3]


def _show(elapsed: float, forward: float, yaw: float, shape: str, state: dict[str, Any] | None) -> None:
    if state is None:
        return
    wheels = state.get("wheels") or {}
    lin = state.get("lin_vel") or [math.nan] * 3
    ang = state.get("ang_vel") or [math.nan] * 3
    faults = ",".join(state.get("faults") or []) or "none"
    line = (
        f"t={elapsed:6.1f}s cmd {forward:+.2f} m/s {yaw:+.2f} rad/s {shape:6s} | "
        f"wheels m/s {_num(wheels.get('left')):+.2f} {_num(wheels.get('right')):+.2f} | "
        f"est {_num(lin[0]):+.2f} m/s {_num(ang[2]):+.2f} rad/s W {_num(state.get('width')):.2f} m | faults {faults}"
    )
    print("\r" + line, end="", flush=True)


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) else math.nan


def _config(path: Path, *, listen: int, connect: tuple[int, ...]) -> Path:
    endpoints = ", ".join(f"'tcp/127.0.0.1:{p}'" for p in connect)
    path.write_text(
        "robot: {id: demo}\n"
        f"zenoh: {{mode: peer, listen: ['tcp/127.0.0.1:{listen}'], connect: [{endpoints}], "
        "multicast_scouting: false}\n"
    )
    return path
