"""sd_notify: messages reach a real AF_UNIX datagram socket; nothing ever raises into the control loop."""

from __future__ import annotations

import os
import socket
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from goatd.sdnotify import SdNotifier, socket_address, watchdog_interval_s

RECV_TIMEOUT_S = 2.0


@pytest.fixture
def systemd_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    """A socket standing in for systemd's: bound in tmp_path (or a short temp dir: sun_path has 108 bytes)."""
    short = None
    path = tmp_path / "notify.sock"
    if len(str(path)) > 100:
        short = tempfile.mkdtemp(prefix="sdn")
        path = Path(short) / "n.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(RECV_TIMEOUT_S)
    yield sock, str(path)
    sock.close()
    path.unlink(missing_ok=True)
    if short is not None:
        os.rmdir(short)


def received(sock: socket.socket) -> str:
    return sock.recv(4096).decode()


def test_messages_arrive(systemd_socket: tuple[socket.socket, str]) -> None:
    sock, path = systemd_socket
    notifier = SdNotifier({"NOTIFY_SOCKET": path})
    assert notifier.enabled
    assert notifier.ready("bring-up done")
    assert received(sock) == "READY=1\nSTATUS=bring-up done"
    assert notifier.status("tick 20 Hz\nlate 0")
    assert received(sock) == "STATUS=tick 20 Hz late 0"
    assert notifier.watchdog()
    assert received(sock) == "WATCHDOG=1"
    assert notifier.stopping()
    assert received(sock) == "STOPPING=1"
    assert (notifier.sent, notifier.failures) == (4, 0)
    notifier.close()
    notifier.close()


def test_abstract_socket() -> None:
    name = f"goatd-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(RECV_TIMEOUT_S)
    try:
        notifier = SdNotifier({"NOTIFY_SOCKET": "@" + name})
        assert notifier.ready()
        assert received(sock) == "READY=1"
    finally:
        sock.close()


def test_watchdog_pings_at_half_the_timeout(systemd_socket: tuple[socket.socket, str]) -> None:
    sock, path = systemd_socket
    notifier = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())})
    assert notifier.watchdog_interval_s == pytest.approx(1.0)
    ticks = [k * 0.05 for k in range(61)]  # 3 s of a 20 Hz loop, on its own clock
    pinged = [t for t in ticks if notifier.watchdog_due(t)]
    assert pinged == pytest.approx([0.0, 1.0, 2.0, 3.0])
    assert [received(sock) for _ in pinged] == ["WATCHDOG=1"] * 4


def test_no_socket_is_a_no_op() -> None:
    notifier = SdNotifier({})
    assert not notifier.enabled
    assert not notifier.ready()
    assert not notifier.watchdog_due(0.0)
    assert (notifier.sent, notifier.failures, notifier.last_error) == (0, 0, None)


def test_failures_are_counted_never_raised(tmp_path: Path) -> None:
    notifier = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens")})
    assert not notifier.ready()
    assert not notifier.watchdog()
    assert notifier.failures == 2
    assert notifier.last_error is not None and "FileNotFoundError" in notifier.last_error


def test_full_socket_does_not_block(systemd_socket: tuple[socket.socket, str]) -> None:
    sock, path = systemd_socket
    notifier = SdNotifier({"NOTIFY_SOCKET": path})
    # Nobody reads: the receive queue fills and a blocking send would hang the loop; ours fails and counts.
    for _ in range(10_000):
        if not notifier.status("x" * 1000):
            break
    assert notifier.failures >= 1
    assert sock.recv(4096)  # the messages that fit did arrive


def test_unsupported_socket_is_reported() -> None:
    notifier = SdNotifier({"NOTIFY_SOCKET": "vsock:2:1234"})
    assert not notifier.enabled
    assert notifier.last_error == "unsupported NOTIFY_SOCKET 'vsock:2:1234'"
    assert not notifier.ready()


def test_socket_address_forms() -> None:
    assert socket_address("/run/systemd/notify") == "/run/systemd/notify"
    assert socket_address("@abstract") == b"\0abstract"
    assert socket_address("@") is None
    assert socket_address("relative") is None


@pytest.mark.parametrize(
    ("env", "interval"),
    [
        ({}, None),
        ({"WATCHDOG_USEC": "2000000"}, 1.0),
        ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": "4242"}, 0.25),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}, None),  # meant for another process
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "x"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "-5"}, None),
        ({"WATCHDOG_USEC": "two seconds"}, None),
    ],
)
def test_watchdog_usec_parsing(env: dict[str, str], interval: float | None) -> None:
    assert watchdog_interval_s(env, pid=4242) == (None if interval is None else pytest.approx(interval))
