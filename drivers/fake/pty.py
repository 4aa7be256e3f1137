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
from drivers.wire import BITS_PER_BYTE, wire_time_s

WRITE_STALL_S = 1.0
"""How long a write may wait for a client that has stopped reading before the bytes are dropped."""


class PtyPort:
    """A raw pseudo-terminal pair whose slave path stands in for /dev/ttyUSBn."""

    def __init__(self, baudrate: int | None = None, *, adapter_latency_s: float | None = None) -> None:
        """``baudrate`` paces :meth:`write` like a real link would; None writes as fast as the kernel takes it.

        ``adapter_latency_s`` (with a baud rate) hands the client what crossed the wire in each such period, as a
        USB-serial adapter's latency timer (an FTDI's 1 ms) or a UART's receive FIFO does: one write arrives in
        pieces. None: each write arrives whole, once its last byte has crossed the wire."""
        if adapter_latency_s is not None and not (baudrate and adapter_latency_s > 0):
            raise ValueError(f"adapter_latency_s needs a baud rate and a positive period, got {adapter_latency_s}")
        self._master, self._slave = os.openpty()
        # A fresh pty is in canonical mode with echo on: both would corrupt binary protocols.
        tty.setraw(self._master)
        tty.setraw(self._slave)
        # Keeping our own slave descriptor open means the master never reads EIO between client sessions.
        self.path = os.ttyname(self._slave)
        self.baudrate = baudrate
        self._piece_bytes = (
            None
            if adapter_latency_s is None or not baudrate
            else max(1, round(adapter_latency_s * baudrate / BITS_PER_BYTE))
        )
        """Bytes that cross the wire in one adapter period."""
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
        """Send bytes to the client, arriving when the last of them would have crossed the wire at the baud rate
        (with ``adapter_latency_s``: piece by piece, each when its last byte has).

        The bytes are held back until then rather than sent at once and followed by a pause: a reader must not
        see a whole reply earlier than a real line could deliver it. A client that stops reading for longer than
        WRITE_STALL_S loses the rest of ``data`` (as bytes on a real line are lost), so the emulator never hangs.
        """
        if self._closed:
            raise PortError(f"{self.path}: emulator port is closed")
        step = self._piece_bytes or len(data)
        # One deadline for the whole write, pieces included: when its last byte leaves the wire, then the stall
        # allowance.
        wire_s = wire_time_s(len(data), self.baudrate) if self.baudrate else 0.0
        give_up_at = max(time.monotonic(), self._wire_free_at) + wire_s + WRITE_STALL_S
        for start in range(0, len(data), max(1, step)):
            piece = data[start : start + step]
            if self.baudrate:
                # Absolute schedule: the wire is busy until the previous bytes have left, then for these.
                now = time.monotonic()
                self._wire_free_at = max(now, self._wire_free_at) + wire_time_s(len(piece), self.baudrate)
                delay = self._wire_free_at - now
                if delay > 0:
                    time.sleep(delay)
            if not self._send(piece, give_up_at):
                return

    def _send(self, data: bytes, give_up_at: float) -> bool:
        """Hand ``data`` to the kernel; False when the client did not take it by ``give_up_at`` (the rest dropped)."""
        view = memoryview(data)
        while view:
            try:
                sent = os.write(self._master, view)
            except BlockingIOError:
                if time.monotonic() > give_up_at:
                    return False
                select.select([], [self._master], [], 0.01)
                continue
            except OSError as exc:
                raise PortError(f"{self.path}: {exc.strerror}") from exc
            view = view[sent:]
        return True

    def close(self) -> None:
        """Close both ends: a client's next read or write fails, as when a USB adapter is unplugged."""
        if self._closed:
            return
        self._closed = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
