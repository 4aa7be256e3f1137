"""The device end of a pseudo-terminal, for emulators that must look like a serial port to real drivers.

A client (pyserial, dynamixel-sdk) opens :attr:`PtyPort.path`; the emulator reads and writes the master side.
A pty does not pace bytes, so :meth:`PtyPort.write` can hold the emulator back to the configured baud rate, and
it never sets line state (DTR/RTS raise ENOTTY on a pty).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import time
import tty

from drivers.errors import PortError

BITS_PER_BYTE = 10
"""Start bit, 8 data bits, stop bit."""


class PtyPort:
    """A raw pseudo-terminal pair whose slave path stands in for /dev/ttyUSBn."""

    def __init__(self, baudrate: int | None = None) -> None:
        """``baudrate`` paces :meth:`write` like a real link would; None writes as fast as the kernel takes it."""
        self._master, self._slave = os.openpty()
        # A fresh pty is in canonical mode with echo on: both would corrupt binary protocols.
        tty.setraw(self._master)
        tty.setraw(self._slave)
        # Keeping our own slave descriptor open means the master never reads EIO between client sessions.
        self.path = os.ttyname(self._slave)
        self.baudrate = baudrate
        self._wire_free_at = 0.0
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def fileno(self) -> int:
        return self._master

    def read(self, timeout_s: float) -> bytes:
        """Bytes the client wrote, waiting at most ``timeout_s``; b"" on timeout."""
        if self._closed:
            raise PortError(f"{self.path}: emulator port is closed")
        ready, _, _ = select.select([self._master], [], [], max(0.0, timeout_s))
        if not ready:
            return b""
        try:
            return os.read(self._master, 4096)
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                raise PortError(f"{self.path}: {exc.strerror}") from exc
            raise

    def write(self, data: bytes) -> None:
        """Send bytes to the client, paced to the baud rate when one is set."""
        if self._closed:
            raise PortError(f"{self.path}: emulator port is closed")
        view = memoryview(data)
        while view:
            try:
                sent = os.write(self._master, view)
            except BlockingIOError:
                select.select([], [self._master], [], 0.01)
                continue
            except OSError as exc:
                raise PortError(f"{self.path}: {exc.strerror}") from exc
            view = view[sent:]
        if self.baudrate:
            # Absolute schedule: the wire is busy until the previous bytes have left, then for these.
            now = time.monotonic()
            start = max(now, self._wire_free_at)
            self._wire_free_at = start + len(data) * BITS_PER_BYTE / self.baudrate
            delay = self._wire_free_at - now
            if delay > 0:
                time.sleep(delay)

    def drain_input(self) -> None:
        """Discard whatever the client has written and we have not read."""
        while not self._closed and select.select([self._master], [], [], 0)[0]:
            try:
                if not os.read(self._master, 4096):
                    return
            except OSError:
                return

    def close(self) -> None:
        """Close both ends: a client's next read or write fails, as when a USB adapter is unplugged."""
        if self._closed:
            return
        self._closed = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
