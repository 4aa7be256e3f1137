"""``goatd demo`` (what ``make run`` runs): the simulated robot, the daemon, and a scripted operator, no hardware
needed, watchable from a second terminal with ``goatd sub``.

Three processes, as on the robot and its operator's laptop: ``goatd sim`` (the MuJoCo GOAT behind the emulated
XM430-W350 bus and MTi on pseudo-terminals), ``goatd run`` (the daemon, with the shipped estimator, on those
ptys), and this one, which plays a 34 s drive-and-morph script over and over as an operator would (``cmd/vel``
every 0.1 s, ``cmd/morph`` on each change of shape) and shows a line of what the daemon publishes on ``state``.
The three talk Zenoh over loopback only (the rig of :mod:`bench.sim.rig`). The robot id is ``demo`` and the
daemon listens on the fixed loopback port ``--port`` (default 7450), so that a ready-made subscriber
config, ``sub.yaml`` in ``--dir`` (default ``/tmp/goatd-demo``, which also holds the children's configs and
stderr logs), works for every run; the demo prints the command that uses it. Ctrl-C (or ``--seconds``) stops
the operator, then the daemon (wheels to zero, wheel torque off), then the simulator.

As on the robot, commands are not open: the demo makes throw-away credentials for mutual TLS in ``--dir``/keys
each run (goatd.keys: a CA, the robot's certificate, one for its operator and one for ``goatd sub``, a reader),
and the daemon admits only the operator's certificate to command it.
"""

from __future__ import annotations

import argparse
import math
import shutil
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from goatd.commands.signals import stop_event

if TYPE_CHECKING:
    from bench.sim.rig import Daemon
    from goatd.zenoh_session import TlsSettings

ROBOT = "demo"
DEFAULT_PORT = 7450
"""The daemon's loopback Zenoh port, the one an observer connects to (7447, zenoh's own default, is left to a
router that may run on the machine)."""
DEFAULT_DIR = Path(tempfile.gettempdir()) / "goatd-demo"


@dataclass(frozen=True, slots=True)
class Step:
    """From ``start_s`` into the script: drive at (``forward_m_s``, ``yaw_rad_s``) in ``shape``, as ``what`` says."""

    start_s: float
    forward_m_s: float
    yaw_rad_s: float
    shape: str
    what: str


# A loop of what the robot does in the lab. The rover is the driving shape and the circle the turning one
# (paper §I); each morph gets time to finish before the next drive.
SCRIPT: tuple[Step, ...] = (
    Step(0.0, 0.0, 0.0, "rover", "stand still as the rover"),
    Step(8.0, 0.3, 0.0, "rover", "drive forward at 0.3 m/s"),
    Step(12.0, -0.3, 0.0, "rover", "drive back at 0.3 m/s"),
    Step(16.0, 0.0, 0.0, "circle", "morph into the circle"),
    Step(24.0, 0.0, 0.6, "circle", "turn in place at +0.6 rad/s (counter-clockwise)"),
    Step(28.0, 0.0, -0.6, "circle", "turn in place at -0.6 rad/s (clockwise)"),
    Step(32.0, 0.0, 0.0, "circle", "stand still; then the script starts again"),
)
SCRIPT_PERIOD_S = 34.0
TICK_S = 0.1
"""How often the main loop looks at the script and the latest state."""
VIEW_PERIOD_S = 0.25
"""The status line's refresh on a terminal (one line in place)."""
LOG_PERIOD_S = 1.0
"""One status line per second when stdout is a pipe or a file (no carriage returns in logs)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=math.inf, help="stop after this long (default: Ctrl-C)")
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"the daemon's Zenoh port on 127.0.0.1, where goatd sub connects (default: {DEFAULT_PORT})",
    )
    parser.add_argument(
        "--dir",
        type=Path,
        default=DEFAULT_DIR,
        help=f"where sub.yaml, the children's configs and their logs go (default: {DEFAULT_DIR})",
    )


def run(args: argparse.Namespace) -> int:
    from bench.sim.rig import loopback_yaml
    from goatd.keys import KeysError, robot_and_operators
    from goatd.zenoh_session import TlsSettings

    if not args.seconds > 0:
        print("goatd demo: --seconds must be positive", file=sys.stderr)
        return 2
    if not 0 < args.port < 65536 or _port_in_use(args.port):
        print(
            f"goatd demo: port {args.port} on 127.0.0.1 is not free (is another goatd demo running?); "
            "choose another with --port",
            file=sys.stderr,
        )
        return 2
    sub_config, bridge_config = args.dir / "sub.yaml", args.dir / "bridge.yaml"
    try:
        args.dir.mkdir(parents=True, exist_ok=True)
        keys = robot_and_operators(args.dir / "keys", ROBOT, ["operator", "viewer"], overwrite=True)
        credentials = {
            name: TlsSettings(ca=str(c.ca), certificate=str(c.certificate), private_key=str(c.private_key))
            for name, c in keys.items()
        }
        sub_config.write_text(
            f"# goatd sub --config {sub_config}: watch goatd demo (robot {ROBOT}, daemon on 127.0.0.1:{args.port})\n"
            + loopback_yaml(ROBOT, tls=credentials["viewer"], tls_connect=(args.port,))
        )
        # The demo's script drives; the bridge shows, as a viewer, and leaves cmd_vel alone.
        bridge_config.write_text(
            f"# goatd bridge --config {bridge_config}: the demo in ROS 2 (rmw_zenoh router on tcp/localhost:7447)"
            " and Foxglove (ws://127.0.0.1:8765)\n"
            + loopback_yaml(ROBOT, tls=credentials["viewer"], tls_connect=(args.port,))
            + "bridge: {forward_cmd_vel: false}\n"
        )
    except (OSError, KeysError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else str(exc)
        print(f"goatd demo: cannot write {sub_config} and its keys ({reason}); choose another --dir", file=sys.stderr)
        return 2
    _introduce(args, sub_config, bridge_config)
    # Ctrl-C in a terminal reaches the children too (one process group): they exit cleanly on SIGINT, and the
    # rig's SIGTERM then finds them gone.
    with stop_event() as stop:
        return _run(args, stop, credentials)


def _run(args: argparse.Namespace, stop: threading.Event, credentials: dict[str, TlsSettings]) -> int:
    from bench.sim.rig import RigError, daemon, simulator

    out = Status(sys.stdout)
    started = time.monotonic()
    try:
        out.say("starting the simulator (goatd sim)...")
        with simulator(args.dir, ROBOT, name="sim") as sim:
            out.say(f"simulated GOAT: motor bus on {sim.motor_port}, IMU on {sim.imu_port}")
            out.say("starting the daemon (goatd run: torch, the estimator, the motors' bring-up)...")
            with daemon(
                args.dir,
                sim,
                topics=("state",),
                port=args.port,
                keep=1,
                ready=False,
                name="daemon",
                tls=credentials["robot"],
                operator_tls=credentials["operator"],
                operators=["operator"],
            ) as robot:
                if not robot.wait_ready(stop=stop):
                    out.interrupted("stopped during bring-up")
                    return 0
                out.say(f"bring-up done in {time.monotonic() - started:.0f} s: the daemon is publishing state")
                _drive(robot, args.seconds, stop, out)
                code = robot.stop()
    except RigError as exc:
        if stop.is_set():  # a child that was starting when Ctrl-C came exits with it
            out.interrupted("stopped during bring-up")
            return 0
        out.end()
        print(f"goatd demo: {exc}", file=sys.stderr)
        return 1
    if code != 0:
        out.end()
        print(f"goatd demo: the daemon exited {code}; its log is {robot.stderr_path}", file=sys.stderr)
        return 1
    out.say(f"stopped after {time.monotonic() - started:.0f} s: wheels at zero, wheel torque off")
    return 0


def _introduce(args: argparse.Namespace, sub_config: Path, bridge_config: Path) -> None:
    how_long = (
        "It runs until you press Ctrl-C; the script repeats every 34 s."
        if math.isinf(args.seconds)
        else f"It stops by itself after {args.seconds:g} s of driving; Ctrl-C stops it sooner."
    )
    print(
        "goatd demo: the simulated GOAT driven through the real daemon, no hardware needed.\n"
        "  goatd sim    the MuJoCo robot behind emulated XM430 motors and an MTi IMU on pseudo-terminals\n"
        "  goatd run    the daemon, with the shipped estimator, on those pseudo-terminals\n"
        "  this one     the operator: a 34 s drive-and-morph script over Zenoh, and a line of the daemon's state\n"
        f"Bring-up takes 10 to 30 s. {how_long}\n"
        "\n"
        "Watch it from a second terminal:\n"
        f"    {_goatd()} sub --config {sub_config}\n"
        "or in Foxglove (ws://127.0.0.1:8765) and ROS 2 (rmw_zenoh, /demo/...):\n"
        f"    {_goatd()} bridge --config {bridge_config}\n"
        f"(robot id {ROBOT}, the daemon's Zenoh on tcp/127.0.0.1:{args.port}; configs and logs in {args.dir})\n",
        flush=True,
    )


def _drive(run: Daemon, seconds: float, stop: threading.Event, out: Status) -> None:
    from bench.sim.rig import Operator

    t0 = time.monotonic()
    step: Step | None = None
    next_view = t0
    with Operator(run.session, ROBOT, script=lambda t: _command(_step(t))) as operator:
        while not stop.is_set() and run.process.poll() is None:
            elapsed = time.monotonic() - t0
            if elapsed >= seconds:
                break
            now = _step(elapsed)
            if now is not step:
                if step is None or now.shape != step.shape:
                    operator.morph(now.shape)
                step = now
                out.say(f"t={elapsed:6.1f}s  {now.what}")
            if time.monotonic() >= next_view:
                next_view += out.period_s
                state = run.latest()
                if state is not None:
                    out.show(_line(elapsed, step, state))
            stop.wait(TICK_S)


def _step(t_s: float) -> Step:
    t_s %= SCRIPT_PERIOD_S
    return [s for s in SCRIPT if s.start_s <= t_s][-1]


def _command(step: Step) -> tuple[float, float]:
    return step.forward_m_s, step.yaw_rad_s


def _line(elapsed: float, step: Step, state: dict[str, Any]) -> str:
    wheels = state.get("wheels") or {}
    lin = state.get("lin_vel") or [math.nan] * 3
    ang = state.get("ang_vel") or [math.nan] * 3
    faults = ",".join(state.get("faults") or []) or "none"
    return (
        f"t={elapsed:6.1f}s cmd {step.forward_m_s:+.2f} m/s {step.yaw_rad_s:+.2f} rad/s {step.shape:6s} | "
        f"wheels m/s {_num(wheels.get('left')):+.2f} {_num(wheels.get('right')):+.2f} | "
        f"est {_num(lin[0]):+.2f} m/s {_num(ang[2]):+.2f} rad/s W {_num(state.get('width')):.2f} m | faults {faults}"
    )


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) else math.nan


class Status:
    """Messages, one a line, and a status line: kept in place on a terminal, one line a second elsewhere."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.period_s = VIEW_PERIOD_S if self.tty else LOG_PERIOD_S
        self._open = False

    def say(self, text: str) -> None:
        self.end()
        print(text, file=self.stream, flush=True)

    def show(self, line: str) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K" + line)
            self.stream.flush()
            self._open = True
        else:
            print(line, file=self.stream, flush=True)

    def interrupted(self, text: str) -> None:
        """``text`` on a line of its own, after the ``^C`` that a terminal echoes where the cursor stood."""
        self.say(("\n" if self.tty and not self._open else "") + text)

    def end(self) -> None:
        """Finish the status line in place, so that what follows starts on a line of its own."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False


def _port_in_use(port: int) -> bool:
    """Whether something listens on 127.0.0.1:``port`` (a closed connection waiting out TIME_WAIT does not count:
    zenoh binds with SO_REUSEADDR too)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _goatd() -> str:
    """How a second terminal runs this same goatd: ``goatd`` when that is the one on PATH, else its full path
    (a virtual environment that is not activated there), else through this interpreter."""
    script = Path(sys.argv[0])
    if script.name == "goatd":
        on_path = shutil.which("goatd")
        if on_path is not None and Path(on_path).resolve() == script.resolve():
            return "goatd"
        return str(script.absolute())
    return f"{sys.executable} -m goatd"
