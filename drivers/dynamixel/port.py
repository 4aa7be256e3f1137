"""A dynamixel-sdk ``PortHandler`` that waits in the kernel and sizes its timeouts for this robot's adapter.

The stock handler opens the port with ``timeout=0`` and the packet handler polls ``readPort`` until a deadline
passes, so every wait for a status packet spins a core and holds the GIL (the daemon's event loop then runs late).
Its deadlines also assume the FTDI default 16 ms latency timer and use the wall clock, which NTP may step.

:class:`LowLatencyPortHandler` keeps the SDK's packet logic untouched and changes only the waiting:

* ``readPort`` blocks in ``poll()`` until a byte arrives or the packet deadline passes, then returns what the
  kernel has; the SDK's loop therefore wakes once per burst of bytes, not once per microsecond;
* time comes from ``time.monotonic()``;
* a reply's deadline is the wire time of the instruction just sent plus the reply, plus two latency-timer
  periods (a USB-serial adapter may deliver a reply in two USB transfers, each held up to one period), plus a
  margin for the host's scheduling jitter (``motors.reply_margin_s``);
* a deadline the host slept through is not taken as silence: when this thread wakes up past it by more than the
  margin with nothing received (the process was not scheduled, and neither perhaps was the USB completion or
  an in-process emulator), it listens for one more margin before the SDK may call the reply missing;
* ``writePort`` stuffs what the SDK sends (it never does itself: drivers.dynamixel.protocol.stuff_instruction).

Like the SDK it has no locking: one thread owns the port (see :mod:`drivers.dynamixel.bus`).
"""

from __future__ import annotations

import logging
import math
import select
import termios
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

import serial
from dynamixel_sdk import PortHandler

from drivers.dynamixel.protocol import stuff_instruction
from drivers.errors import PortError
from drivers.wire import wire_time_s

log = logging.getLogger(__name__)

_T = TypeVar("_T")

DEFAULT_MARGIN_S = 0.004
"""Slack for the motor's own processing time and the host's scheduling jitter: a few ms of jitter is normal for
CPython on a Raspberry Pi 5 under load. With it a missing reply costs ~7 ms at 1 Mbit/s and a 1 ms latency
timer, still a fifth of the stock SDK's 34 ms."""

# dynamixel-sdk keeps time in milliseconds; these constants make the unit visible at each conversion.
_MS_PER_S = 1000.0


def reply_timeout_s(
    tx_bytes: int, rx_bytes: int, baudrate: int, latency_timer_s: float, margin_s: float = DEFAULT_MARGIN_S
) -> float:
    """Seconds to wait for a reply of ``rx_bytes`` after sending ``tx_bytes``: wire time, adapter latency, margin."""
    return wire_time_s(tx_bytes + rx_bytes, baudrate) + 2.0 * latency_timer_s + margin_s


class LowLatencyPortHandler(PortHandler):  # type: ignore[misc]  # the SDK is untyped
    """A ``PortHandler`` whose reads block in the kernel until bytes arrive or the packet deadline passes."""

    # Attributes the SDK's untyped base class sets, declared so the type checker knows them.
    port_name: str
    baudrate: int
    is_open: bool
    is_using: bool
    ser: serial.Serial | None
    packet_start_time: float
    packet_timeout: float
    tx_time_per_byte: float

    def __init__(self, port_name: str, *, latency_timer_s: float = 0.001, margin_s: float = DEFAULT_MARGIN_S) -> None:
        super().__init__(port_name)
        self.latency_timer_s = latency_timer_s
        self.margin_s = margin_s
        self._last_tx_bytes = 0
        self._poller: select.poll | None = None
        self._grace_given = False
        """Whether the current deadline has already been extended once for a host stall (reset per deadline)."""

    # --- opening and closing --------------------------------------------------------------------------------

    def setupPort(self, cflag_baud: int) -> bool:
        if self.is_open:
            self.closePort()
        try:
            # exclusive: a second master on a half-duplex bus (another goatd, a probe) corrupts both.
            self.ser = serial.Serial(
                port=self.port_name, baudrate=self.baudrate, bytesize=serial.EIGHTBITS, timeout=0, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortError(f"{self.port_name}: cannot open at {self.baudrate} bit/s: {exc}") from exc
        try:
            self.ser.set_low_latency_mode(True)
        except (ValueError, OSError, AttributeError) as exc:
            # A pty or a non-FTDI adapter has no ASYNC_LOW_LATENCY; the udev latency timer does the real work.
            log.debug("%s: low-latency mode unavailable (%s)", self.port_name, exc)
        self._poller = select.poll()
        self._poller.register(self.ser.fileno(), select.POLLIN | select.POLLPRI)
        self.is_open = True
        self.tx_time_per_byte = wire_time_s(1, self.baudrate) * _MS_PER_S
        self.clearPort()
        return True

    def closePort(self) -> None:
        self.is_open = False
        self.is_using = False
        self._poller = None
        if self.ser is not None:
            try:
                self.ser.close()
            except (serial.SerialException, OSError, termios.error) as exc:
                log.warning("%s: error while closing: %s", self.port_name, exc)

    # --- byte I/O -------------------------------------------------------------------------------------------

    def clearPort(self) -> None:
        self._guard(lambda ser: ser.reset_input_buffer())

    def writePort(self, packet: Sequence[int]) -> int:
        # The SDK hands over its packets unstuffed: stuff them here, the one place every byte goes out. The SDK
        # compares the count returned with its own packet's length, so a fully sent stuffed packet counts as that.
        data = stuff_instruction(bytes(packet))
        self._last_tx_bytes = len(data)
        written = self._guard(lambda ser: ser.write(data) or 0)
        return len(packet) if written == len(data) else 0  # short: the SDK reports COMM_TX_FAIL

    def readPort(self, length: int) -> bytes:
        if length <= 0:
            return b""
        return self._guard(lambda ser: self._wait_and_read(ser, length))

    def getBytesAvailable(self) -> int:
        return self._guard(lambda ser: ser.in_waiting)

    def _wait_and_read(self, ser: serial.Serial, length: int) -> bytes:
        deadline_s = self._deadline_s()
        remaining_s = deadline_s - time.monotonic()
        if remaining_s > 0 and ser.in_waiting == 0:
            self._poll(remaining_s)
        data = ser.read(length)
        if data or self._grace_given:
            return data
        overslept_s = time.monotonic() - deadline_s
        if overslept_s > self.margin_s:
            # The host was not running for much of the reply window, so the silence proves nothing; on a real
            # adapter a reply that came meanwhile is already buffered, and this costs one margin at most.
            self._grace_given = True
            self.packet_timeout += (overslept_s + self.margin_s) * _MS_PER_S
            log.debug("%s: woke %.1f ms past a reply deadline; listening once more", self.port_name, overslept_s * 1e3)
            self._poll(self.margin_s)
            data = ser.read(length)
        return data

    def _poll(self, timeout_s: float) -> None:
        if self._poller is not None:
            # poll() takes whole milliseconds; round up so it never wakes just before the deadline and spins.
            self._poller.poll(math.ceil(timeout_s * _MS_PER_S))

    # --- deadlines (the SDK's interface is in milliseconds) -------------------------------------------------

    def setPacketTimeout(self, packet_length: int) -> None:
        self.packet_start_time = self.getCurrentTime()
        timeout_s = reply_timeout_s(
            self._last_tx_bytes, packet_length, self.baudrate, self.latency_timer_s, self.margin_s
        )
        self.packet_timeout = timeout_s * _MS_PER_S
        self._grace_given = False

    def setPacketTimeoutMillis(self, msec: float) -> None:
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = msec
        self._grace_given = False

    def getCurrentTime(self) -> float:
        return time.monotonic() * _MS_PER_S

    def getTimeSinceStart(self) -> float:
        # The monotonic clock never steps back, so the SDK's wall-clock correction is not needed.
        return float(self.getCurrentTime() - self.packet_start_time)

    def _deadline_s(self) -> float:
        return float(self.packet_start_time + self.packet_timeout) / _MS_PER_S

    def _guard(self, operation: Callable[[serial.Serial], _T]) -> _T:
        """Run a serial operation, turning the port vanishing into PortError and freeing the SDK's busy flag."""
        try:
            if self.ser is None or not self.is_open:
                raise serial.PortNotOpenError()
            return operation(self.ser)
        except (serial.SerialException, OSError, termios.error) as exc:
            # termios.error is not an OSError: pyserial lets it through from tcflush on a hung-up tty.
            # The SDK sets is_using before I/O and clears it only on its success paths; clear it here or every
            # later transaction would report COMM_PORT_BUSY.
            self.is_using = False
            raise PortError(f"{self.port_name}: {exc}") from exc
