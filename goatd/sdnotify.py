"""A tiny sd_notify(3) client: tell systemd the daemon is ready, alive, busy with what, or stopping.

systemd's protocol is one datagram of newline-separated ``KEY=value`` lines to the AF_UNIX socket named by
``$NOTIFY_SOCKET`` (a leading ``@`` names an abstract socket: a NUL byte on the wire). No libsystemd is needed.

The control loop calls this every tick, so nothing here may hurt it: without ``$NOTIFY_SOCKET`` (not started by
systemd, or a unit without Type=notify) every call is a no-op; the socket is non-blocking, so a busy systemd can
never stall a tick; and a failure to send is counted and remembered, never raised. A watchdog ping that cannot be
sent is what the watchdog is for: systemd then restarts the daemon.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Mapping

WATCHDOG_FRACTION = 0.5
"""Ping at half the watchdog timeout, as sd_watchdog_enabled(3) recommends: one late ping is not yet fatal."""


def watchdog_interval_s(env: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """Seconds between WATCHDOG=1 pings: half of ``$WATCHDOG_USEC``, or None when no watchdog is asked for.

    None also when ``$WATCHDOG_PID`` is set and names another process (the variables were inherited by a child)
    or when ``$WATCHDOG_USEC`` is not a positive integer."""
    env = os.environ if env is None else env
    raw_usec = env.get("WATCHDOG_USEC")
    if raw_usec is None:
        return None
    raw_pid = env.get("WATCHDOG_PID")
    if raw_pid is not None:
        try:
            if int(raw_pid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    try:
        usec = int(raw_usec)
    except ValueError:
        return None
    if usec <= 0:
        return None
    return usec * 1e-6 * WATCHDOG_FRACTION


def socket_address(value: str) -> str | bytes | None:
    """The address to send to for a ``$NOTIFY_SOCKET`` value: a filesystem path, an abstract name (``@name`` ->
    ``b"\\0name"``), or None for anything else (vsock: and other transports are not supported here)."""
    if value.startswith("/"):
        return value
    if value.startswith("@") and len(value) > 1:
        return b"\0" + value[1:].encode()
    return None


class SdNotifier:
    """Sends notifications to systemd; a no-op when the process was not started with ``$NOTIFY_SOCKET``."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        raw = env.get("NOTIFY_SOCKET", "")
        self._address = socket_address(raw) if raw else None
        self.sent = 0
        """Datagrams systemd's socket accepted."""
        self.failures = 0
        """Datagrams that could not be sent (counted, never raised)."""
        self.last_error: str | None = None
        """The most recent failure, for diagnostics; an unsupported ``$NOTIFY_SOCKET`` is one from the start."""
        if raw and self._address is None:
            self.last_error = f"unsupported NOTIFY_SOCKET {raw!r}"
        self.watchdog_interval_s = watchdog_interval_s(env)
        """Half of WATCHDOG_USEC, or None: the daemon has no watchdog to feed."""
        self._sock: socket.socket | None = None
        self._last_ping_s: float | None = None

    @property
    def enabled(self) -> bool:
        """A notification socket was given: messages are sent."""
        return self._address is not None

    def notify(self, *lines: str) -> bool:
        """Send one datagram of ``KEY=value`` lines. True if the socket took it; False if disabled or failed."""
        if self._address is None:
            return False
        payload = "\n".join(lines).encode("utf-8", "replace")
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(payload, self._address)
        except OSError as exc:
            # Socket gone (systemd restarting), queue full (EAGAIN), permission: count it, drop the socket so
            # the next call starts clean, and let the control loop carry on.
            self.failures += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            self._drop_socket()
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """READY=1 (with a STATUS= line): bring-up is done; systemd starts the watchdog clock now."""
        return self.notify("READY=1", *([] if status is None else [_status_line(status)]))

    def status(self, text: str) -> bool:
        """STATUS=text: one line shown by ``systemctl status`` (newlines become spaces)."""
        return self.notify(_status_line(text))

    def watchdog(self) -> bool:
        """WATCHDOG=1: the loop is alive."""
        return self.notify("WATCHDOG=1")

    def watchdog_due(self, now_s: float) -> bool:
        """Ping the watchdog if ``watchdog_interval_s`` has passed since the last ping (``now_s``: monotonic
        seconds, the loop's own clock). Call it every tick; True when a ping was sent. Only a loop that keeps
        ticking keeps pinging, so a stalled loop is killed by systemd."""
        interval = self.watchdog_interval_s
        if interval is None or self._address is None:
            return False
        if self._last_ping_s is not None and now_s - self._last_ping_s < interval:
            return False
        # The attempt counts as the ping even if it failed: retrying every tick would only hammer a broken socket.
        self._last_ping_s = now_s
        return self.watchdog()

    def stopping(self, status: str | None = None) -> bool:
        """STOPPING=1: shutdown has begun (systemd stops expecting watchdog pings)."""
        return self.notify("STOPPING=1", *([] if status is None else [_status_line(status)]))

    def close(self) -> None:
        """Release the socket. Idempotent; a later notify() opens a new one."""
        self._drop_socket()

    def _drop_socket(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()


def _status_line(text: str) -> str:
    return "STATUS=" + " ".join(text.splitlines())
