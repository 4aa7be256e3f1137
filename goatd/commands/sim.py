"""``goatd sim``: the simulated GOAT in real time behind the emulated motor bus and IMU, for the real daemon.

The first two lines on stdout end with the pty path of the 6-motor XM430 bus and of the MTi, in that order::

    motors: /dev/pts/5
    imu: /dev/pts/6

Point ``motors.port`` and ``imu.port`` there (or ``goatd probe``). While it runs it publishes the motion-capture
ground truth on ``goat/<robot.id>/mocap`` (see bench/sim/mocap.py), forwards a scenario's drive and morph
commands on ``goat/<robot.id>/cmd/vel`` and ``cmd/morph``, and takes faults as JSON on
``goat/<robot.id>/sim/fault``: the scenario ``fault:`` syntax, e.g. ``{"detach_tendon": "left"}``, or a fault of
the links (bench/sim/link_faults.py), e.g. ``{"motors_silent": true}``, ``{"imu_mute_s": 2}``,
``{"hardware_error": {"motor": "wheel.front_left", "error": "overload"}}``. A query on ``goat/<robot.id>/sim/motors``
answers the emulated motors' goal, torque and hardware-error registers by ID, in motor units, and when each goal
velocity last changed (``goal_velocity_since_s``, monotonic s). SIGTERM or
SIGINT ends it; ``--record-mocap`` then writes the take as a Motive CSV export, and the last stdout line is a
JSON summary of how well real time was held.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from goatd.commands.arguments import CONFIG_SEARCH, find_config
from goatd.commands.signals import stop_event


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        help=f"motor IDs, baud rates, robot id, zenoh (default: {CONFIG_SEARCH}, else built-in, robot id 'sim')",
    )
    parser.add_argument("--scenario", help="scenario name (bench/scenarios/) or YAML path; default: hold the circle")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise and random teleoperation")
    parser.add_argument(
        "--seconds", type=float, help="stop after this much simulated time (default: scenario or Ctrl-C)"
    )
    parser.add_argument("--no-zenoh", action="store_true", help="no Zenoh session: no mocap, commands or faults")
    parser.add_argument(
        "--mocap-rate", type=float, default=100.0, help="motion-capture frames per second (default 100)"
    )
    parser.add_argument("--record-mocap", metavar="CSV", help="write the motion capture as a Motive CSV export on exit")
    parser.add_argument(
        "--imu-adapter-latency-ms",
        type=float,
        help="hand the IMU's frames over in the pieces a USB-serial adapter with this latency timer delivers "
        "(an FTDI's: 1); default: each frame whole",
    )


def run(args: argparse.Namespace) -> int:
    from bench.sim import scenario as scenarios
    from bench.sim.bridge import Bridge, mocap_rate_hz
    from bench.sim.forward import ZenohDriver
    from bench.sim.mocap import Fanout, MocapPublisher, MocapRecorder
    from goatd.daemon import config
    from goatd.zenoh_session import open_session

    path = find_config(args.config, required=False)
    cfg = config.load(path) if path else config.loads("robot: {id: sim}\n", source="<defaults>")
    scenario = scenarios.load(args.scenario) if args.scenario else None
    if not 1.0 <= args.mocap_rate <= 1000.0:
        print("goatd sim: --mocap-rate must be within 1..1000 Hz", file=sys.stderr)
        return 2
    if args.imu_adapter_latency_ms is not None and not 0.0 < args.imu_adapter_latency_ms <= 100.0:
        print("goatd sim: --imu-adapter-latency-ms must be within (0, 100]", file=sys.stderr)
        return 2
    rate_hz = mocap_rate_hz(args.mocap_rate)
    if abs(rate_hz - args.mocap_rate) > 1e-6:
        print(f"goatd sim: mocap at {rate_hz:.4g} Hz, the nearest whole number of physics slices", file=sys.stderr)
    with stop_event() as stop:
        session = None if args.no_zenoh else open_session(cfg.zenoh)
        publisher = driver = subscriber = queryable = None
        recorder = MocapRecorder(rate_hz) if args.record_mocap else None
        try:
            if session is not None:
                publisher = MocapPublisher(session, cfg.robot.id, rate_hz)
                driver = ZenohDriver(session, cfg.robot.id) if scenario is not None else None
            bridge = Bridge(
                cfg,
                scenario=scenario,
                seed=args.seed,
                mocap_rate_hz=rate_hz,
                mocap=Fanout([publisher, recorder]),
                driver=driver,
                imu_adapter_latency_s=_ms_to_s(args.imu_adapter_latency_ms),
            )
            if bridge.plant.radius_mismatch:
                print(f"goatd sim: warning: {bridge.plant.radius_mismatch}", file=sys.stderr)
            if session is not None:
                subscriber = session.declare_subscriber(f"goat/{cfg.robot.id}/sim/fault", _fault_handler(bridge))
                queryable = session.declare_queryable(f"goat/{cfg.robot.id}/sim/motors", _motors_handler(bridge))
            with bridge:
                print(f"motors: {bridge.motor_port}", flush=True)
                print(f"imu: {bridge.imu_port}", flush=True)
                name = scenario.name if scenario is not None else "hold the circle"
                print(f"goatd sim: {name}; robot {cfg.robot.id!r}; mocap on goat/{cfg.robot.id}/mocap", file=sys.stderr)
                bridge.run(stop, args.seconds)
            if recorder is not None and len(recorder):
                recorder.save(args.record_mocap, take_name=scenario.name if scenario else "goatd_sim")
            summary: dict[str, Any] = bridge.stats.summary(bridge.slice_s)
            summary["mocap_frames"] = publisher.published if publisher is not None else len(recorder or ())
            print(json.dumps({"stats": summary}), flush=True)
        finally:
            for declared in (subscriber, queryable):
                if declared is not None:
                    declared.undeclare()  # type: ignore[no-untyped-call]
            for closable in (driver, publisher):
                if closable is not None:
                    closable.close()
            if session is not None:
                session.close()  # type: ignore[no-untyped-call]
    return 0


MOTOR_REGISTERS = ("goal_velocity", "goal_position", "torque_enable", "hardware_error_status")


def _motors_handler(bridge: Any) -> Any:
    """A Zenoh queryable: what the emulated motors hold now, in motor units, by ID (what the daemon really wrote)."""

    def handle(query: Any) -> None:
        motors = {
            str(motor_id): {name: bridge.bus.register(motor_id, name) for name in MOTOR_REGISTERS}
            | {"goal_velocity_since_s": bridge.bus.goal_velocity_since_s(motor_id)}
            for motor_id in bridge.plant.ids
        }
        query.reply(query.key_expr, json.dumps(motors))

    return handle


def _fault_handler(bridge: Any) -> Any:
    """A Zenoh callback: validate the fault and hand it to the physics thread; a bad one is reported, not fatal."""
    from bench.sim.link_faults import LinkFault, is_link_fault
    from bench.sim.scenario import Fault
    from goatd.base.errors import ConfigError
    from goatd.base.schema import section

    def handle(sample: Any) -> None:
        source = f"goat/.../sim/fault ({sample.key_expr})"
        try:
            data = json.loads(sample.payload.to_string())
            fault = section(LinkFault if is_link_fault(data) else Fault, data, source=source)
        except (ValueError, ConfigError) as exc:
            print(f"goatd sim: rejected fault: {exc}", file=sys.stderr, flush=True)
            return
        bridge.inject(fault)
        print(f"goatd sim: fault injected: {fault}", file=sys.stderr, flush=True)

    return handle


def _ms_to_s(value_ms: float | None) -> float | None:
    return None if value_ms is None else value_ms / 1e3
