"""Who may drive the robot: the real ``goatd run`` on ``goatd sim`` over mutual TLS with Zenoh's access control,
and Zenoh's user/password login with the same rules, all on loopback.

The wheels are judged where it matters, at the emulated motors (``sim/motors``: the goal velocities the daemon
really wrote), and the daemon's own count of the commands it heard says whether a refused peer's ever reached it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path

import pytest
import zenoh

from bench.sim.rig import Daemon, daemon, simulator
from goatd.daemon.app import security_status
from goatd.keys import Credentials, issue, robot_and_operators
from goatd.zenoh_session import (
    TlsSettings,
    UserPasswordSettings,
    ZenohError,
    ZenohSettings,
    free_loopback_port,
    key,
    open_session,
)

ROBOT = "sec"
DRIVE = json.dumps({"lin": 0.3, "yaw": 0.0})
TRY_S = 2.0
"""How long a peer keeps sending before its commands are judged ignored: four times the command timeout."""
REACT_TIMEOUT_S = 10.0
pytestmark = pytest.mark.timeout(150)


def tls(credentials: Credentials) -> TlsSettings:
    return TlsSettings(
        ca=str(credentials.ca), certificate=str(credentials.certificate), private_key=str(credentials.private_key)
    )


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Credentials]:
    folder = tmp_path_factory.mktemp("keys")
    made = robot_and_operators(folder, ROBOT, ["operator", "reader"], hosts=("127.0.0.1", "localhost"))
    made["expired"] = issue(
        folder,
        folder / "ca.pem",
        folder / "ca.key",
        "operator",
        file_stem="expired",
        not_before=datetime(2020, 1, 1, tzinfo=UTC),
        not_after=datetime(2020, 2, 1, tzinfo=UTC),
    )
    # The right name, from a CA the robot never heard of.
    made["stranger"] = robot_and_operators(tmp_path_factory.mktemp("other_ca"), ROBOT, ["operator"])["operator"]
    return made


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory, keys: dict[str, Credentials]) -> Iterator[Daemon]:
    tmp = tmp_path_factory.mktemp("robot")
    with (
        simulator(tmp, ROBOT) as sim,
        daemon(
            tmp,
            sim,
            topics=("state", "diag"),
            tls=tls(keys["robot"]),
            operator_tls=tls(keys["operator"]),
            operators=["operator"],
        ) as run,
    ):
        yield run


def _peer(run: Daemon, credentials: Credentials | None) -> zenoh.Session:
    """A session reaching the daemon's TLS port with ``credentials``, or a plain TCP one without any."""
    port = run.port
    if credentials is None:
        settings = ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",), multicast_scouting=False)
    else:
        settings = ZenohSettings(connect=(f"tls/127.0.0.1:{port}",), multicast_scouting=False, tls=tls(credentials))
    return open_session(settings)


def _goals(run: Daemon) -> list[int]:
    """The four wheels' goal velocities at the emulated motors (motor units)."""
    replies = list(run.session.get(key(run.robot, "sim/motors"), timeout=5.0))
    assert replies and replies[0].ok is not None
    motors = json.loads(replies[0].ok.payload.to_string())
    return [int(motors[str(i)]["goal_velocity"]) for i in (11, 12, 13, 14)]


def _heard(run: Daemon) -> int:
    diag = run.wait_for("diag", lambda d: True, REACT_TIMEOUT_S)
    return int(diag["commands"]["received"].get("cmd/vel", 0))


def _standing(run: Daemon) -> None:
    run.wait_for("state", lambda s: s["cmd"]["lin"] == 0.0 and s["wheels"]["left"] == 0.0, REACT_TIMEOUT_S)
    deadline = time.monotonic() + REACT_TIMEOUT_S
    while any(_goals(run)):
        assert time.monotonic() < deadline, "the wheels did not stop"
        time.sleep(0.1)


def _send_for(session: zenoh.Session, run: Daemon, seconds: float) -> None:
    publisher = session.declare_publisher(key(run.robot, "cmd/vel"))
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            publisher.put(DRIVE)
            time.sleep(0.1)
    finally:
        publisher.undeclare()  # type: ignore[no-untyped-call]


def test_the_operator_drives_the_wheels(robot: Daemon) -> None:
    _standing(robot)
    publisher = robot.session.declare_publisher(key(robot.robot, "cmd/vel"))
    try:
        deadline = time.monotonic() + REACT_TIMEOUT_S
        while not all(_goals(robot)):
            assert time.monotonic() < deadline, "the operator's cmd/vel never reached the wheels"
            publisher.put(DRIVE)
            time.sleep(0.1)
    finally:
        publisher.undeclare()  # type: ignore[no-untyped-call]
    _standing(robot)  # the command timeout stops them again


@pytest.mark.parametrize("who", ["no certificate", "another CA", "expired", "reader"])
def test_a_peer_that_is_not_an_operator_never_moves_the_wheels(
    robot: Daemon, keys: dict[str, Credentials], who: str
) -> None:
    credentials = {"no certificate": None, "another CA": keys["stranger"], "expired": keys["expired"]}.get(
        who, keys["reader"]
    )
    _standing(robot)
    heard = _heard(robot)
    session = _peer(robot, credentials)
    try:
        publisher = session.declare_publisher(key(robot.robot, "cmd/vel"))
        end = time.monotonic() + TRY_S
        while time.monotonic() < end:
            publisher.put(DRIVE)
            assert not any(_goals(robot)), f"{who}: the wheels moved"
            time.sleep(0.1)
        publisher.undeclare()  # type: ignore[no-untyped-call]
    finally:
        session.close()  # type: ignore[no-untyped-call]
    assert _heard(robot) == heard, f"{who}: a command reached the daemon"
    assert robot.latest("state") is not None and robot.latest("state")["cmd"]["lin"] == 0.0  # type: ignore[index]


def test_telemetry_reaches_a_reader_and_nobody_without_a_certificate_from_the_robot_ca(
    robot: Daemon, keys: dict[str, Credentials]
) -> None:
    for who, credentials, expected in (("reader", keys["reader"], True), ("another CA", keys["stranger"], False)):
        session = _peer(robot, credentials)
        received: list[bytes] = []
        try:
            subscriber = session.declare_subscriber(key(robot.robot, "state"), _collect(received))
            deadline = time.monotonic() + (REACT_TIMEOUT_S if expected else TRY_S)
            while not received and time.monotonic() < deadline:
                time.sleep(0.05)
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        finally:
            session.close()  # type: ignore[no-untyped-call]
        assert bool(received) == expected, who
        if expected:
            assert json.loads(received[0])["schema"] == "goatd.state/1"


def _collect(into: list[bytes]) -> Callable[[zenoh.Sample], None]:
    return lambda sample: into.append(sample.payload.to_bytes())


def test_diag_says_how_peers_are_authenticated(robot: Daemon) -> None:
    diag = robot.wait_for("diag", lambda d: True, REACT_TIMEOUT_S)
    assert diag["security"] == {
        "authentication": "tls",
        "operators": ["operator"],
        "commands_open": False,
        "warning": None,
    }


# --- user/password, and the rules, without the daemon -----------------------------------------------------------


def _usrpwd_robot(tmp_path: Path) -> tuple[ZenohSettings, int]:
    users = tmp_path / "users.txt"
    users.write_text("alice:alice-secret\nbob:bob-secret\n")
    users.chmod(0o600)
    port = free_loopback_port()
    return (
        ZenohSettings(
            listen=(f"tcp/127.0.0.1:{port}",),
            multicast_scouting=False,
            usrpwd=UserPasswordSettings(users_file=str(users)),
            operators=("alice",),
        ),
        port,
    )


def _login(tmp_path: Path, port: int, user: str, password: str) -> ZenohSettings:
    secret = tmp_path / f"{user}-{password}.txt"
    secret.write_text(password + "\n")
    return ZenohSettings(
        connect=(f"tcp/127.0.0.1:{port}",),
        multicast_scouting=False,
        usrpwd=UserPasswordSettings(user=user, password_file=str(secret)),
    )


def test_with_usrpwd_only_an_operator_with_the_right_password_commands(tmp_path: Path) -> None:
    settings, port = _usrpwd_robot(tmp_path)
    robot_session = open_session(settings, robot_id=ROBOT)
    heard: list[str] = []
    subscriber = robot_session.declare_subscriber(
        key(ROBOT, "cmd/vel"), lambda sample: heard.append(sample.payload.to_string())
    )
    try:
        for user, password, delivered in (
            ("alice", "wrong", False),
            ("mallory", "alice-secret", False),
            ("bob", "bob-secret", False),  # logged in, but not an operator
            ("alice", "alice-secret", True),
        ):
            session = open_session(_login(tmp_path, port, user, password))
            try:
                before = len(heard)
                deadline = time.monotonic() + (REACT_TIMEOUT_S if delivered else TRY_S)
                while len(heard) == before and time.monotonic() < deadline:
                    session.put(key(ROBOT, "cmd/vel"), f"{user}:{password}")
                    time.sleep(0.1)
                assert (len(heard) > before) == delivered, (user, password)
            finally:
                session.close()  # type: ignore[no-untyped-call]
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        robot_session.close()  # type: ignore[no-untyped-call]


def test_missing_credentials_are_named_before_zenoh_is_asked(tmp_path: Path) -> None:
    settings = ZenohSettings(
        listen=("tls/127.0.0.1:1",),
        tls=TlsSettings(ca=str(tmp_path / "ca.pem"), certificate="/nope/robot.pem", private_key="/nope/robot.key"),
    )
    with pytest.raises(ZenohError, match=r"credentials are missing: .*ca\.pem.*goatd keys"):
        open_session(settings, robot_id=ROBOT)


def test_open_commands_beyond_loopback_are_flagged() -> None:
    assert security_status(ZenohSettings())["commands_open"]  # zenoh's default: every interface, scouting on
    warning = security_status(ZenohSettings(listen=("tcp/0.0.0.0:7447",), multicast_scouting=False))["warning"]
    assert warning is not None and "COMMANDS ARE OPEN" in warning and "tcp/0.0.0.0:7447" in warning
    loopback = ZenohSettings(listen=("tcp/127.0.0.1:7447",), multicast_scouting=False)
    assert security_status(loopback) == {
        "authentication": "open",
        "operators": [],
        "commands_open": False,
        "warning": None,
    }
