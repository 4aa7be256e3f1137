"""The hardware-in-the-loop rig: ``goatd sim`` and ``goatd run`` in their own processes on loopback Zenoh, with
this process as the operator, as on the robot and its operator's laptop. ``goatd demo``, the end-to-end tests,
the benchmarks and the closed-loop experiments all run on it.

* :func:`write_config`: a goatd config whose ``zenoh:`` section keeps a process on 127.0.0.1, without scouting.
* :func:`simulator`: ``goatd sim`` in a child; yields once it has printed its two pty paths.
* :func:`daemon`: ``goatd run`` on a simulator's ptys with a config of the caller's choosing, and a session of
  this process connected to both; yields once the daemon's first state arrived. Several daemons may run one
  after the other against one simulator.
* :class:`Messages`: the JSON messages of some topics, collected by topic; :class:`Operator`: ``cmd/vel`` at a
  joystick's rate on its own thread.

Every wait is bounded, a child that fails to come up is reported with the tail of its stderr (kept in a file
next to its config), and every child gets SIGTERM, then SIGKILL, on the way out.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from bench.sim.process import sim_in_subprocess
from drivers.errors import PortError
from drivers.fake.process import terminate
from goatd.base.errors import GoatdError
from goatd.keys import robot_and_operators
from goatd.zenoh_session import TlsSettings, ZenohSettings, free_loopback_port, key, open_session

HOST = "127.0.0.1"
DAEMON_START_TIMEOUT_S = 60.0
"""Python, torch, the estimator's warm-up and the motors' bring-up, on a loaded 2-core machine."""
COMMAND_PERIOD_S = 0.1
"""How often the operator repeats ``cmd/vel``: well inside the daemon's command timeout (0.5 s)."""
STDERR_TAIL_CHARS = 4000
POLL_S = 0.02

Command = tuple[float, float]
"""(forward m/s, yaw rad/s), as ``cmd/vel`` carries them."""


def loopback_keys(tmp: Path) -> dict[str, TlsSettings]:
    """Mutual-TLS credentials for a rig on 127.0.0.1 (goatd.keys, in ``tmp``/keys): ``robot``, ``operator``,
    ``reader``, and ``stranger``, the operator's name from another CA."""
    made = robot_and_operators(tmp / "keys", "rig", ["operator", "reader"], hosts=("127.0.0.1", "localhost"))
    made["stranger"] = robot_and_operators(tmp / "other_ca", "rig", ["operator"])["operator"]
    return {
        name: TlsSettings(ca=str(c.ca), certificate=str(c.certificate), private_key=str(c.private_key))
        for name, c in made.items()
    }


class RigError(GoatdError):
    """The simulator or the daemon did not come up, died, or never published what was waited for."""


def endpoint(port: int, protocol: str = "tcp") -> str:
    """The loopback endpoint of ``port`` (TCP, or TLS); port 0 listens on a port the OS picks."""
    return f"{protocol}/{HOST}:{port}"


def loopback_yaml(
    robot: str,
    *,
    listen: int = 0,
    connect: Sequence[int] = (),
    tls: TlsSettings | None = None,
    operators: Sequence[str] = (),
    tls_connect: Sequence[int] = (),
) -> str:
    """The ``robot:`` and ``zenoh:`` sections of a peer that listens on 127.0.0.1:``listen`` (0: any free port;
    zenoh's own default would listen on every interface) and connects to the given loopback ports. With ``tls``
    it listens on a ``tls/`` endpoint with those credentials, admitting ``operators`` to command it, and reaches the
    ports in ``tls_connect`` over TLS."""
    connects = ", ".join([f"'{endpoint(p)}'" for p in connect] + [f"'{endpoint(p, 'tls')}'" for p in tls_connect])
    listens = endpoint(listen, "tls" if tls is not None else "tcp")
    security = ""
    if tls is not None:
        security = (
            f", tls: {{ca: '{tls.ca}', certificate: '{tls.certificate}', private_key: '{tls.private_key}'}}"
            f", operators: [{', '.join(operators)}]"
        )
    return (
        f"robot: {{id: {robot}}}\n"
        f"zenoh: {{mode: peer, listen: ['{listens}'], connect: [{connects}], multicast_scouting: false{security}}}\n"
    )


def write_config(
    path: Path,
    robot: str,
    *,
    listen: int = 0,
    connect: Sequence[int] = (),
    extra: str = "",
    tls: TlsSettings | None = None,
    operators: Sequence[str] = (),
    tls_connect: Sequence[int] = (),
) -> Path:
    """``path``, holding :func:`loopback_yaml` followed by ``extra`` (more sections, YAML)."""
    text = loopback_yaml(robot, listen=listen, connect=connect, tls=tls, operators=operators, tls_connect=tls_connect)
    path.write_text(text + extra)
    return path


def operator_session(
    *ports: int, listen: int = 0, tls: TlsSettings | None = None, tls_ports: Sequence[int] = ()
) -> zenoh.Session:
    """A session of this process on loopback, listening on ``listen`` (0: any free port) and connected to the
    given ports, and over TLS with the credentials ``tls`` to ``tls_ports``; the caller closes it."""
    return open_session(
        ZenohSettings(
            mode="peer",
            listen=(endpoint(listen),),
            connect=tuple(endpoint(p) for p in ports) + tuple(endpoint(p, "tls") for p in tls_ports),
            multicast_scouting=False,
            tls=tls,
        )
    )


@dataclass
class Child:
    """A goatd child process whose stderr goes to a file."""

    process: subprocess.Popen[bytes]
    stderr_path: Path

    def stderr(self) -> str:
        """The last STDERR_TAIL_CHARS of what it wrote to stderr."""
        try:
            return self.stderr_path.read_text(errors="replace")[-STDERR_TAIL_CHARS:]
        except FileNotFoundError:
            return ""

    def check(self, what: str) -> None:
        """Raise RigError, with its stderr, if the child has exited."""
        code = self.process.poll()
        if code is not None:
            raise RigError(f"{what} exited with status {code}; its stderr:\n{self.stderr()}")


@dataclass
class Simulator(Child):
    robot: str
    port: int | None
    """Where its Zenoh session listens (None with --no-zenoh)."""
    motor_port: str
    imu_port: str

    @property
    def endpoint(self) -> str:
        assert self.port is not None, "goatd sim runs without Zenoh"
        return endpoint(self.port)

    def stop(self) -> tuple[int, list[str], str]:
        """SIGTERM (SIGKILL if it lingers); its exit status, the stdout lines after the pty paths, and its stderr."""
        code = terminate(self.process)
        assert self.process.stdout is not None
        rest = self.process.stdout.read().decode(errors="replace")
        return code, rest.splitlines(), self.stderr()


@contextmanager
def simulator(
    tmp: Path, robot: str, *args: str, zenoh: bool = True, name: str = "", config_yaml: str = ""
) -> Iterator[Simulator]:
    """``goatd sim ARGS`` for robot id ``robot``, listening on a free loopback port (or ``--no-zenoh``); its config
    (the rig's, then ``config_yaml``: e.g. the motors' baud rate its emulator paces) and stderr go to
    ``tmp``/``name``.yaml and .err (``name`` defaults to sim_<port>)."""
    port = free_loopback_port() if zenoh else None
    stem = name or (f"sim_{port}" if port else f"sim_{time.monotonic_ns()}")
    config = (
        ("--config", str(write_config(tmp / f"{stem}.yaml", robot, listen=port, extra=config_yaml)))
        if port
        else ("--no-zenoh",)
    )
    stderr_path = tmp / f"{stem}.err"
    with ExitStack() as stack:
        with stderr_path.open("wb") as err:
            try:
                process = stack.enter_context(sim_in_subprocess(*config, *args, stderr=err.fileno()))
            except PortError as exc:
                tail = stderr_path.read_text(errors="replace")[-STDERR_TAIL_CHARS:]
                raise RigError(f"{exc}; its stderr:\n{tail}") from exc
        yield Simulator(process.process, stderr_path, robot, port, process.motor_port, process.imu_port)


class Messages:
    """The JSON messages on goat/<robot>/<topic> for each topic, in arrival order; zenoh's threads add them, any
    thread reads them. ``keep`` bounds how many are kept per topic (the oldest go first); the indices that
    :meth:`count` returns and ``since`` takes count every message received. A payload that is not JSON is
    skipped."""

    def __init__(self, session: zenoh.Session, robot: str, topics: Sequence[str], keep: int | None = None) -> None:
        self._lock = threading.Lock()
        self._kept: dict[str, deque[dict[str, Any]]] = {t: deque(maxlen=keep) for t in topics}
        self._counts = dict.fromkeys(topics, 0)
        self._subscribers = [session.declare_subscriber(key(robot, t), self._receiver(t)) for t in topics]

    def _receiver(self, topic: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                message = json.loads(sample.payload.to_string())
            except ValueError:
                return
            with self._lock:
                self._kept[topic].append(message)
                self._counts[topic] += 1

        return on_sample

    def all(self, topic: str) -> list[dict[str, Any]]:
        with self._lock:
            return list(self._kept[topic])

    def latest(self, topic: str) -> dict[str, Any] | None:
        with self._lock:
            kept = self._kept[topic]
            return kept[-1] if kept else None

    def count(self, topic: str) -> int:
        """How many have arrived on ``topic`` so far."""
        with self._lock:
            return self._counts[topic]

    def since(self, topic: str, index: int) -> tuple[list[dict[str, Any]], int]:
        """The messages from the ``index``-th on (those still kept) and the count so far."""
        with self._lock:
            kept, total = self._kept[topic], self._counts[topic]
            return list(kept)[max(0, len(kept) - (total - index)) :], total

    def wait_for(
        self,
        topic: str,
        predicate: Callable[[dict[str, Any]], bool],
        timeout_s: float,
        *,
        since: int | None = None,
        check: Callable[[], None] = lambda: None,
    ) -> dict[str, Any]:
        """The first message from the ``since``-th on (default: the latest now) that satisfies ``predicate``,
        within ``timeout_s``; ``check`` runs between polls (to raise when a process died)."""
        index = max(0, self.count(topic) - 1) if since is None else since
        deadline = time.monotonic() + timeout_s
        while True:
            messages, index = self.since(topic, index)
            for message in messages:
                if predicate(message):
                    return message
            check()
            if time.monotonic() > deadline:
                last = self.latest(topic)
                raise RigError(f"no {topic} message satisfied the condition in {timeout_s:g} s; the last: {last}")
            time.sleep(POLL_S)

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]


@dataclass
class Daemon(Child):
    robot: str
    port: int
    """Where its Zenoh session listens: an observer (``goatd sub``) connects here."""
    motor_port: str
    session: zenoh.Session
    """This process's, connected to the daemon and the simulator."""
    messages: Messages
    sim: Simulator

    def check_running(self) -> None:
        self.check("goatd run")
        self.sim.check("goatd sim")

    def wait_ready(self, timeout_s: float = DAEMON_START_TIMEOUT_S, stop: threading.Event | None = None) -> bool:
        """Wait for the daemon's first state; False if ``stop`` was set first. RigError if it does not come."""
        deadline = time.monotonic() + timeout_s
        while self.messages.count("state") == 0:
            if stop is not None and stop.is_set():
                return False
            self.check_running()
            if time.monotonic() > deadline:
                raise RigError(f"goatd run published no state within {timeout_s:g} s; its stderr:\n{self.stderr()}")
            time.sleep(POLL_S)
        return True

    def latest(self, topic: str = "state") -> dict[str, Any] | None:
        return self.messages.latest(topic)

    def wait_for(
        self, topic: str, predicate: Callable[[dict[str, Any]], bool], timeout_s: float, *, since: int | None = None
    ) -> dict[str, Any]:
        """:meth:`Messages.wait_for`, failing at once if the daemon or the simulator died."""
        return self.messages.wait_for(topic, predicate, timeout_s, since=since, check=self.check_running)

    def stop(self) -> int:
        """SIGTERM (SIGKILL if it lingers): the daemon stops the wheels and turns their torque off. Its status."""
        return terminate(self.process)


@contextmanager
def daemon(
    tmp: Path,
    sim: Simulator,
    config_yaml: str = "",
    *,
    topics: Sequence[str] = ("state", "diag", "mocap"),
    port: int | None = None,
    env: Mapping[str, str] | None = None,
    keep: int | None = None,
    ready: bool = True,
    name: str = "",
    tls: TlsSettings | None = None,
    operator_tls: TlsSettings | None = None,
    operators: Sequence[str] = (),
) -> Iterator[Daemon]:
    """``goatd run`` on the simulator's ptys with ``config_yaml`` added to its config (robot id and Zenoh are the
    rig's: it listens on ``port``, default a free one), ``env`` added to its environment, and :class:`Messages`
    of ``topics`` (``keep`` per topic) on a session connected to it and the simulator. With ``ready`` it yields
    once the first state arrived (else see :meth:`Daemon.wait_ready`). SIGTERM on exit. With ``tls`` the daemon
    listens over mutual TLS with those credentials, admitting ``operators`` to command it, and this process's
    session reaches it with ``operator_tls``."""
    port = port or free_loopback_port()
    stem = name or f"daemon_{port}"
    config = write_config(tmp / f"{stem}.yaml", sim.robot, listen=port, extra=config_yaml, tls=tls, operators=operators)
    stderr_path = tmp / f"{stem}.err"
    command = [sys.executable, "-m", "goatd", "run", "--config", str(config),
               "--motor-port", sim.motor_port, "--imu-port", sim.imu_port]  # fmt: skip
    with ExitStack() as stack:
        sim_ports = () if sim.port is None else (sim.port,)
        if tls is None:
            session = operator_session(port, *sim_ports)
        else:
            session = operator_session(*sim_ports, tls=operator_tls, tls_ports=(port,))
        stack.callback(session.close)
        messages = Messages(session, sim.robot, ("state", *(t for t in topics if t != "state")), keep)
        stack.callback(messages.close)
        with stderr_path.open("wb") as err:
            process = subprocess.Popen(
                command, stdout=subprocess.DEVNULL, stderr=err, env=None if env is None else {**os.environ, **env}
            )
        stack.callback(terminate, process)
        run = Daemon(process, stderr_path, sim.robot, port, sim.motor_port, session, messages, sim)
        if ready:
            run.wait_ready()
        yield run


class Operator:
    """``cmd/vel`` every ``period_s`` on its own thread, as a teleoperator's joystick sends it: ``command``, which
    any thread may change, or what ``script`` says for the seconds since the start. ``morph`` sends a shape."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        command: Command = (0.0, 0.0),
        *,
        script: Callable[[float], Command] | None = None,
        period_s: float = COMMAND_PERIOD_S,
    ) -> None:
        self.command = command
        self._session, self._robot = session, robot
        self._publisher = session.declare_publisher(key(robot, "cmd/vel"))
        self._script, self._period_s = script, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="operator", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        started = time.monotonic()
        while True:
            if self._script is not None:
                self.command = self._script(time.monotonic() - started)
            lin, yaw = self.command
            self._publisher.put(json.dumps({"lin": lin, "yaw": yaw}))
            if self._stop.wait(self._period_s):
                return

    def morph(self, shape: str) -> None:
        self._session.put(key(self._robot, "cmd/morph"), json.dumps({"shape": shape}))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._publisher.undeclare()  # type: ignore[no-untyped-call]

    def __enter__(self) -> Operator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
