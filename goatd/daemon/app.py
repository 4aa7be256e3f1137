"""Bring-up, signals and teardown of ``goatd run``.

Bring-up order, and why:

1. the config (already loaded by the command);
2. the estimator: loaded and warmed up first, since ``import torch`` and the first traced steps take seconds and
   nothing may be waiting on us yet (the motors' Bus Watchdog would trip);
3. the IMU, then the motors: the IMU's configuration (three acknowledged messages) can outlast the motors' Bus
   Watchdog, which would otherwise trip before the first tick;
4. the Zenoh session and its declarations;
5. SCHED_FIFO for this thread where allowed (goatd.daemon.realtime), READY=1, and the loop.

Teardown (SIGTERM or SIGINT, or a fatal error in the loop): STOPPING=1 first (systemd then stops expecting
watchdog pings while we stop), the wheels to zero and their torque off (``bus.close()`` on the bus thread), the
IMU closed, Zenoh undeclared and closed (a session left open with subscribers hangs the exit).
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import json
import logging
import signal
import time
from collections.abc import Callable
from typing import Any

from drivers.dynamixel.bus import DynamixelBus
from drivers.errors import MotorError
from drivers.interfaces import Imu, MotorBus, MotorSample
from drivers.xsens.mti import XsensMti
from goatd.base import schema
from goatd.daemon import DaemonError
from goatd.daemon.config import Config
from goatd.daemon.controller import Controller
from goatd.daemon.process import ProcessMonitor
from goatd.daemon.realtime import enter_realtime
from goatd.daemon.scheduler import TickLoop, fit_read_budget, motor_names
from goatd.daemon.telemetry import Telemetry
from goatd.sdnotify import SdNotifier
from goatd.zenoh_session import ZenohSettings, listens_beyond_loopback, open_session
from policy.export import load as load_estimator

log = logging.getLogger("goatd.daemon")

BusFactory = Callable[[Config], MotorBus]
ImuFactory = Callable[[Config], Imu]
FIRST_READ_ATTEMPTS = 5


def _dynamixel(cfg: Config) -> MotorBus:
    return DynamixelBus(cfg.motors)


def _xsens(cfg: Config) -> Imu:
    return XsensMti(cfg.imu)


def run(
    cfg: Config,
    *,
    motor_port: str | None = None,
    imu_port: str | None = None,
    bus_factory: BusFactory = _dynamixel,
    imu_factory: ImuFactory = _xsens,
) -> int:
    """The daemon until SIGTERM / SIGINT; 0 on a clean stop. Bring-up failures raise GoatdError."""
    if motor_port is not None:
        cfg = dataclasses.replace(cfg, motors=dataclasses.replace(cfg.motors, port=motor_port))
    if imu_port is not None:
        cfg = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, port=imu_port))
    return asyncio.run(_main(fit_read_budget(cfg), bus_factory, imu_factory))


async def _main(cfg: Config, bus_factory: BusFactory, imu_factory: ImuFactory) -> int:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop.set)
    notifier = SdNotifier()
    started = time.monotonic()

    path = cfg.daemon.estimator_path()
    notifier.status(f"loading the estimator {path}")
    estimator = load_estimator(path)  # warms up inside
    log.info("estimator %s loaded in %.2f s", path, time.monotonic() - started)

    imu = imu_factory(cfg)
    bus = bus_factory(cfg)
    session: Any = None
    telemetry: Telemetry | None = None
    tick: TickLoop | None = None
    monitor = ProcessMonitor()
    try:
        notifier.status("starting the IMU")
        imu.start()
        notifier.status("bringing up the motors")
        bus.open()
        first = _first_read(bus)  # the winch targets start where the tendons are: no morph at start-up
        controller = Controller(
            cfg,
            estimator,
            initial_tendon_m=[w.tendon_length_m for w in first.winches],
            wheel_names=motor_names(bus),
        )
        session = open_session(cfg.zenoh, robot_id=cfg.robot.id)
        security = security_status(cfg.zenoh)
        if security["commands_open"]:
            log.error("%s", security["warning"])
        handlers = {
            "cmd/vel": lambda payload: controller.on_velocity(payload, loop.time()),
            "cmd/morph": controller.on_morph,
            "cmd/reset": controller.on_reset,
            "cmd/reboot": controller.on_reboot,
        }
        config_json = json.dumps(schema.to_dict(cfg), separators=(",", ":"))
        telemetry = Telemetry(session, cfg.robot.id, handlers, config_json)
        # Last, on this thread: every thread started so far keeps normal scheduling; the bus worker, started by
        # the first tick, inherits this one's.
        monitor.start()
        scheduling = enter_realtime(cfg.daemon.realtime_priority)
        tick = TickLoop(
            controller,
            bus,
            imu,
            telemetry.publish,
            notifier,
            poll_commands=telemetry.poll_commands,
            extra_diag=lambda: {
                "zenoh": {
                    "publish_errors": telemetry.publish_errors if telemetry else 0,
                    "handler_errors": telemetry.handler_errors if telemetry else 0,
                },
                "scheduling": scheduling,
                "security": security,
                "process": monitor.latest,
            },
        )
        # Start-up garbage (torch, the model, zenoh) is never collected again: keep the collector off it.
        gc.collect()
        gc.freeze()
        elapsed = time.monotonic() - started
        notifier.ready(f"running at {cfg.control.rate_hz:g} Hz, {scheduling} (bring-up {elapsed:.1f} s)")
        log.info("ready: %s at %g Hz, %s, bring-up %.2f s", cfg.robot.id, cfg.control.rate_hz, scheduling, elapsed)
        await tick.run(stop)
    finally:
        notifier.stopping("stopping: wheels to zero, torque off")
        monitor.stop()
        log.debug("teardown: stopping the motors")
        if tick is not None:
            tick.shutdown()
        else:
            _close_quietly(bus.close)
        log.debug("teardown: closing the IMU")
        _close_quietly(imu.close)
        log.debug("teardown: closing Zenoh")
        if telemetry is not None:
            _close_quietly(telemetry.close)
        if session is not None:
            _close_quietly(session.close)
        notifier.close()
    log.info("stopped")
    return 0


def security_status(settings: ZenohSettings) -> dict[str, Any]:
    """diag's ``security``: how peers are authenticated, and whether anyone who reaches the robot can command it."""
    mode = settings.authentication
    commands_open = mode == "open" and listens_beyond_loopback(settings)
    warning = None
    if commands_open:
        warning = (
            "COMMANDS ARE OPEN: no zenoh.tls or zenoh.usrpwd, and the session is reachable beyond loopback "
            "(listen "
            + (", ".join(settings.listen) or "zenoh's default: every interface")
            + (", multicast scouting on" if settings.multicast_scouting else "")
            + "): any peer on the network can drive this robot. Run goatd keys and set zenoh.tls (README, Security)."
        )
    return {"authentication": mode, "operators": list(settings.operators), "commands_open": commands_open,
            "warning": warning}  # fmt: skip


def _first_read(bus: MotorBus) -> MotorSample:
    # One lost reply right after bring-up is no reason to refuse to start; a bus that stays silent is.
    for _ in range(FIRST_READ_ATTEMPTS - 1):
        try:
            return bus.read()
        except MotorError as exc:
            log.warning("first motor read: %s", exc)
    try:
        return bus.read()
    except MotorError as exc:
        raise DaemonError(f"the motors do not answer after bring-up: {exc}") from exc


def _close_quietly(close: Callable[[], object]) -> None:
    # Teardown goes on whatever one part says: the wheels must stop and Zenoh must close regardless.
    try:
        close()
    except Exception as exc:
        log.error("closing %s: %s", getattr(close, "__qualname__", close), exc)


__all__ = ["DaemonError", "run"]
