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
from drivers.wire import wire_time_s

WRITE_STALL_S = 1.0
"""How long a write may wait for a client that has stopped reading before the bytes are dropped."""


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
        """Send bytes to the client, arriving when the last of them would have crossed the wire at the baud rate.

        The bytes are held back until then rather than sent at once and followed by a pause: a reader must not
        see a whole reply earlier than a real line could deliver it. A client that stops reading for longer than
        WRITE_STALL_S loses the rest of ``data`` (as bytes on a real line are lost), so the emulator never hangs.
        """
        if self._closed:
            raise PortError(f"{self.path}: emulator port is closed")
        if self.baudrate:
            # Absolute schedule: the wire is busy until the previous bytes have left, then for these.
            now = time.monotonic()
            self._wire_free_at = max(now, self._wire_free_at) + wire_time_s(len(data), self.baudrate)
            delay = self._wire_free_at - now
            if delay > 0:
                time.sleep(delay)
        view = memoryview(data)
        give_up_at = time.monotonic() + WRITE_STALL_S
        while view:
            try:
                sent = os.write(self._master, view)
            except BlockingIOError:
                if time.monotonic() > give_up_at:
                    return
                select.select([], [self._master], [], 0.01)
                continue
            except OSError as exc:
                raise PortError(f"{self.path}: {exc.strerror}") from exc
            view = view[sent:]

    def close(self) -> None:
        """Close both ends: a client's next read or write fails, as when a USB adapter is unplugged."""
        if self._closed:
            return
        self._closed = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
