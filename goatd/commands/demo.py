"""``goatd demo`` (what ``make run`` runs): the emulated robot driven through the real drivers, no hardware.

It starts the XM430-W350 bus emulator and the MTi emulator on pseudo-terminals, each in its own process as real
devices would be, brings both up with the real drivers exactly as on the robot, and drives a scripted session
(forward, yaw, morph, stop) at the control rate, showing what the drivers read. The asyncio daemon with the
estimator and the PID replaces the scripted loop in a later issue; the emulated devices and the drivers stay.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType

from drivers.errors import MotorError
from drivers.interfaces import Imu, MotorBus, MotorSample

# (start s, forward m/s, yaw rad/s, tendon left m, tendon right m): a loop of what the robot does in the lab.
SCRIPT: tuple[tuple[float, float, float, float, float], ...] = (
    (0.0, 0.0, 0.0, 0.30, 0.30),
    (2.0, 0.3, 0.0, 0.30, 0.30),
    (6.0, 0.0, 0.8, 0.30, 0.30),
    (9.0, 0.0, 0.0, 0.22, 0.22),
    (12.0, 0.4, 0.0, 0.22, 0.22),
    (15.0, 0.0, 0.0, 0.30, 0.30),
)
SCRIPT_PERIOD_S = 18.0
TRACK_WIDTH_M = 0.8
"""Placeholder wheel separation for mixing the scripted yaw until the estimator supplies the width W."""
BUS_FAULT_LIMIT_S = 0.5
"""A bus that keeps failing this long ends the demo; shorter failures are ridden out (ROBOTIS' driver uses 500 ms)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="config file (default: built-in defaults, robot id 'sim')")
    parser.add_argument("--rate", type=float, default=20.0, help="control rate in Hz (default 20)")
    parser.add_argument("--seconds", type=float, default=math.inf, help="stop after this long (default: Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    from drivers.dynamixel.bus import DynamixelBus
    from drivers.fake.process import fake_in_subprocess
    from drivers.xsens.mti import XsensMti
    from goatd import config

    cfg = config.load(args.config) if args.config else config.loads("robot: {id: sim}\n", source="<defaults>")
    if not args.rate > 0:
        print("goatd demo: --rate must be positive", file=sys.stderr)
        return 2
    wheels = cfg.motors.wheels
    ids = [m.id for m in (wheels.front_left, wheels.rear_left, wheels.rear_right, wheels.front_right)]
    ids += [cfg.motors.winches.left.id, cfg.motors.winches.right.id]

    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Ctrl-C in a terminal reaches the emulators too (same process group); they exit cleanly on SIGINT.

    id_list = ",".join(str(i) for i in ids)
    with (
        fake_in_subprocess("motors", "--ids", id_list, "--baud", str(cfg.motors.baudrate)) as fake_bus,
        fake_in_subprocess("imu", "--rate", str(cfg.imu.rate_hz), "--baud", str(cfg.imu.baudrate)) as fake_imu,
    ):
        print(f"motor bus emulator on {fake_bus.path}, IMU emulator on {fake_imu.path}", flush=True)
        motors = DynamixelBus(dataclasses.replace(cfg.motors, port=fake_bus.path))
        imu = XsensMti(dataclasses.replace(cfg.imu, port=fake_imu.path))
        # The IMU first: its configuration can outlast the motors' bus watchdog, which would then trip at once.
        with imu, motors:
            print("bring-up done: 4 wheels (velocity mode), 2 winches (extended position), MTi streaming", flush=True)
            _drive(motors, imu, 1.0 / args.rate, args.seconds, lambda: stop)
    print("\nstopped: wheels at zero, wheel torque off", flush=True)
    return 0


def _drive(motors: MotorBus, imu: Imu, period_s: float, seconds: float, stopped: Callable[[], bool]) -> None:
    t0 = time.monotonic()
    tick = 0
    last_shown = -math.inf
    failing_since: float | None = None
    while not stopped():
        now = time.monotonic()
        elapsed = now - t0
        if elapsed >= seconds:
            break
        forward, yaw, tendon_l, tendon_r = _script(elapsed % SCRIPT_PERIOD_S)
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


def _script(t_s: float) -> tuple[float, float, float, float]:
    current = SCRIPT[0]
    for step in SCRIPT:
        if step[0] <= t_s:
            current = step
    return current[1], current[2], current[3], current[4]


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
