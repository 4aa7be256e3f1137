"""``goatd demo`` (what ``make run`` runs): the simulated robot driven through the real drivers, no hardware.

It starts ``goatd sim`` in its own process (the MuJoCo GOAT behind the emulated XM430-W350 bus and MTi on
pseudo-terminals, as real devices would sit outside the daemon), brings both up with the real drivers exactly as
on the robot, and drives a scripted session (forward, yaw, morph to the rover, forward, back to the circle) at
the control rate, showing what the drivers read. The asyncio daemon with the estimator and the PID replaces the
scripted loop in a later issue; the simulated robot and the drivers stay.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
import time
from collections.abc import Callable, Mapping
from types import FrameType

from drivers.errors import MotorError
from drivers.interfaces import Imu, MotorBus, MotorSample

# (start s, forward m/s, yaw rad/s, shape): a loop of what the robot does in the lab.
SCRIPT: tuple[tuple[float, float, float, str], ...] = (
    (0.0, 0.0, 0.0, "circle"),
    (2.0, 0.3, 0.0, "circle"),
    (6.0, -0.3, 0.0, "circle"),
    (10.0, 0.0, 0.8, "circle"),
    (14.0, 0.0, 0.0, "rover"),
    (22.0, 0.3, 0.0, "rover"),
    (26.0, -0.3, 0.0, "rover"),
    (30.0, 0.0, 0.0, "circle"),
)
SCRIPT_PERIOD_S = 38.0
TRACK_WIDTH_M = 0.70
"""The circle's width W between the left and right motors, for mixing the scripted yaw until the estimator
supplies the live width."""
BUS_FAULT_LIMIT_S = 0.5
"""A bus that keeps failing this long ends the demo; shorter failures are ridden out (ROBOTIS' driver uses 500 ms)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="config file (default: built-in defaults, robot id 'sim')")
    parser.add_argument("--rate", type=float, default=20.0, help="control rate in Hz (default 20)")
    parser.add_argument("--seconds", type=float, default=math.inf, help="stop after this long (default: Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    from bench.model.shapes import SHAPES
    from bench.sim.process import sim_in_subprocess
    from drivers.dynamixel.bus import DynamixelBus
    from drivers.xsens.mti import XsensMti
    from goatd import config

    cfg = config.load(args.config) if args.config else config.loads("robot: {id: sim}\n", source="<defaults>")
    if not args.rate > 0:
        print("goatd demo: --rate must be positive", file=sys.stderr)
        return 2
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Ctrl-C in a terminal reaches the simulator too (same process group); it exits cleanly on SIGINT.

    sim_args = ["--no-zenoh"] + (["--config", args.config] if args.config else [])
    with sim_in_subprocess(*sim_args) as sim:
        print(f"simulated GOAT: motor bus on {sim.motor_port}, IMU on {sim.imu_port}", flush=True)
        motors = DynamixelBus(dataclasses.replace(cfg.motors, port=sim.motor_port))
        imu = XsensMti(dataclasses.replace(cfg.imu, port=sim.imu_port))
        # The IMU first: its configuration can outlast the motors' bus watchdog, which would then trip at once.
        with imu, motors:
            print("bring-up done: 4 wheels (velocity mode), 2 winches (extended position), MTi streaming", flush=True)
            _drive(motors, imu, 1.0 / args.rate, args.seconds, lambda: stop, shapes=SHAPES)
    print("\nstopped: wheels at zero, wheel torque off", flush=True)
    return 0


def _drive(
    motors: MotorBus,
    imu: Imu,
    period_s: float,
    seconds: float,
    stopped: Callable[[], bool],
    *,
    shapes: Mapping[str, tuple[float, float]],
) -> None:
    t0 = time.monotonic()
    tick = 0
    last_shown = -math.inf
    failing_since: float | None = None
    while not stopped():
        now = time.monotonic()
        elapsed = now - t0
        if elapsed >= seconds:
            break
        forward, yaw, shape = _script(elapsed % SCRIPT_PERIOD_S)
        tendon_l, tendon_r = shapes[shape]
        try:
            sample = motors.read()
            left = forward - TRACK_WIDTH_M / 2 * yaw
            right = forward + TRACK_WIDTH_M / 2 * yaw
            motors.write_wheels((left, left, right, right))
            motors.write_winches((tendon_l, tendon_r))
        except MotorError as exc:
            # One lost tick is noise on a shared half-duplex bus; a bus that stays silent is a fault.
            failing_since = now if failing_since is None else failing_since
            print(f"\nbus error at t={elapsed:.2f} s: {exc}", file=sys.stderr, flush=True)
            if now - failing_since > BUS_FAULT_LIMIT_S:
                raise
        else:
            failing_since = None
            if now - last_shown >= 0.25:
                last_shown = now
                _show(elapsed, forward, yaw, sample, imu)
        tick += 1
        # Absolute deadlines: a late tick does not push every later one back.
        time.sleep(max(0.0, t0 + tick * period_s - time.monotonic()))
    motors.write_wheels((0.0, 0.0, 0.0, 0.0))


def _script(t_s: float) -> tuple[float, float, str]:
    current = SCRIPT[0]
    for step in SCRIPT:
        if step[0] <= t_s:
            current = step
    return current[1], current[2], current[3]


def _show(elapsed: float, forward: float, yaw: float, sample: MotorSample, imu: Imu) -> None:
    wheels = " ".join(f"{w.velocity_m_s:+.2f}" for w in sample.wheels)
    tendons = " ".join(f"{w.tendon_length_m:.3f}" for w in sample.winches)
    latest = imu.latest()
    if latest is None:
        imu_text = "IMU: no sample yet"
    else:
        g = latest.gravity_direction
        stats = imu.stats()
        imu_text = f"g=({g[0]:+.2f},{g[1]:+.2f},{g[2]:+.2f}) {stats.rate_hz:5.1f} Hz age {imu.age_s() * 1e3:4.0f} ms"
    line = (
        f"t={elapsed:6.1f}s cmd {forward:+.2f} m/s {yaw:+.2f} rad/s | wheels m/s {wheels} | tendons m {tendons} | "
        f"{imu_text}"
    )
    print("\r" + line, end="", flush=True)
