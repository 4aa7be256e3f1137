"""The Xsens MTi driver: configure the device over Xbus, then stream MTData2 samples on a background thread.

Thread-safety: ``start()`` and ``close()`` belong to the owner's thread. ``latest()``, ``age_s()``, ``stats()``,
``connected``, ``error`` and ``info`` may be called from any thread, including an asyncio event loop:
``latest()`` reads one reference and takes no lock; ``stats()`` holds a lock only while the reader thread
finishes the chunk in hand (microseconds). Nothing but :mod:`drivers.errors` leaves this module.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import select
import termios
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import serial

from drivers.errors import DriverError, FrameError, ImuDeviceError, ImuError, ImuNoAnswer, PortError
from drivers.interfaces import Imu, ImuSample, ImuStats
from drivers.wire import wire_time_s
from drivers.xsens import mtdata2
from drivers.xsens.messages import ACK, Mid, mid_name
from drivers.xsens.settings import FULL_FRAME_BYTES, ImuSettings
from drivers.xsens.xbus import Frame, XbusParser, build_frame
from goatd.base.threadname import show_thread_name

_log = logging.getLogger(__name__)

GO_TO_CONFIG_ATTEMPTS = 3
"""A streaming device can miss a GoToConfig arriving while it is busy sending; resending is the documented cure."""
OTHER_ATTEMPTS = 2
RATE_WINDOW_S = 1.0
"""The measured rate covers frames that arrived in this recent window."""
CLOSE_JOIN_S = 1.0
"""Upper bound on how long close() waits for the reader thread."""
WRITE_TIMEOUT_S = 1.0
REOPEN_FIRST_S = 0.1
REOPEN_MAX_S = 2.0
"""A lost port is reopened after REOPEN_FIRST_S, the wait doubling to REOPEN_MAX_S: a re-plugged USB adapter is
back within about a second, and one that is not does not come back faster for being hammered."""
READ_BYTES = 4096
"""More than the kernel's tty buffer holds: one read takes everything that has arrived."""
MIN_WAIT_S = 0.0005
"""A frame's rest due sooner than this is read as it comes: a shorter sleep saves no wake-up."""
_ARRIVALS_KEPT = 4096
"""Arrival times kept for the rate: more than a window's worth at the fastest output (2000 Hz)."""
_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class MtiInfo:
    """What the device says about itself (read in config mode)."""

    device_id: int
    product_code: str
    firmware: str


class XsensMti(Imu):
    """An Xsens MTi on a serial port, streaming MTData2 (see the module docstring for thread-safety).

    A sample lacking an item (a device left with another stored configuration, ``configure: false``) carries
    NaN for the missing vectors, -1 for a missing packet counter and 0 for a missing status word.
    """

    def __init__(self, settings: ImuSettings) -> None:
        self._settings = settings
        self._serial: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._latest: ImuSample | None = None
        self._error: DriverError | None = None
        self._info: MtiInfo | None = None
        # The reader thread owns these; _lock lets stats() read a consistent set.
        self._lock = threading.Lock()
        self._parser = XbusParser()
        self._frames = 0
        self._counter_gaps = 0
        self._decode_errors = 0
        self._last_counter: int | None = None
        self._arrivals: deque[float] = deque(maxlen=_ARRIVALS_KEPT)
        self._after_ack: list[Frame] = []  # frames that came in the same read as the last ack
        self._lost_since_s: float | None = None
        self._reopens = 0
        self._reads = 0
        """Reads that brought bytes while streaming (for the wake-ups per frame)."""
        self._max_wait_s = wire_time_s(FULL_FRAME_BYTES, settings.baudrate)
        """The longest sleep for a frame's rest: a false start may announce kilobytes that never come."""
        self._wake: tuple[int, int] | None = None
        """A pipe (read end, write end) that close() writes to, waking the reader from its wait for bytes."""

    # --- Imu ------------------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._serial is not None or self._closed:
            raise RuntimeError("XsensMti.start() may be called once")
        self._bring_up()
        self._wake = os.pipe()
        os.set_blocking(self._wake[1], False)
        self._thread = threading.Thread(target=self._read_loop, name=f"imu-reader:{self._settings.port}", daemon=True)
        self._thread.start()

    def latest(self) -> ImuSample | None:
        return self._latest

    def _bring_up(self) -> None:
        """Open the port and configure the device; on failure the port is released. From here the reader thread
        waits in the kernel for bytes (:meth:`_stream`)."""
        self._serial = self._open()
        try:
            if self._settings.configure:
                self._configure()
                # Samples that arrived with the GoToMeasurement ack are the first of the new stream.
                with self._lock:
                    self._publish(self._after_ack, time.monotonic())
        except BaseException:
            self._release_port()
            raise

    def stats(self) -> ImuStats:
        with self._lock:
            return ImuStats(
                frames=self._frames,
                bad_checksums=self._parser.bad_checksums,
                resyncs=self._parser.resyncs,
                counter_gaps=self._counter_gaps,
                rate_hz=self._measured_rate_hz(time.monotonic()),
                reopens=self._reopens,
                reads=self._reads,
            )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        thread, wake = self._thread, self._wake
        if thread is not None and wake is not None:
            with contextlib.suppress(OSError):  # a full pipe: a wake-up is already waiting
                os.write(wake[1], b"\0")
            thread.join(timeout=CLOSE_JOIN_S)
            if thread.is_alive():
                _log.warning("%s: IMU reader thread did not stop within %.1f s", self._settings.port, CLOSE_JOIN_S)
            else:  # a reader still running may yet wait on the pipe: it is left open then
                for fd in wake:
                    os.close(fd)
        self._release_port()

    # --- link state -----------------------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """True while streaming: started, not closed, and the port has not failed."""
        return self._thread is not None and not self._closed and self._error is None

    @property
    def lost_since_s(self) -> float | None:
        """When the port was lost (monotonic s), while the reader thread tries to reopen it; None while streaming."""
        return self._lost_since_s

    @property
    def error(self) -> DriverError | None:
        """Why streaming stopped (the port vanished, say); None while healthy. Raise it to propagate."""
        return self._error

    @property
    def info(self) -> MtiInfo | None:
        """Device identity, read during configuration; None with ``configure: false`` or if it went unanswered."""
        return self._info

    @property
    def decode_errors(self) -> int:
        """MTData2 frames whose checksum passed but whose items did not decode."""
        with self._lock:
            return self._decode_errors

    # --- configuration (caller's thread, before the reader exists) ------------------------------------------

    def _open(self) -> serial.Serial:
        s = self._settings
        try:
            # timeout=0: reads never block; _receive() (configuring) and _stream() (streaming) wait in the kernel.
            return serial.Serial(
                port=s.port, baudrate=s.baudrate, timeout=0, write_timeout=WRITE_TIMEOUT_S, exclusive=True
            )
        except (OSError, ValueError) as exc:  # SerialException is an OSError
            raise PortError(f"{s.port}: cannot open the IMU port at {s.baudrate} bit/s: {exc}") from exc

    def _configure(self) -> None:
        self._request(Mid.GO_TO_CONFIG, attempts=GO_TO_CONFIG_ATTEMPTS)
        self._info = self._read_info()
        wanted = mtdata2.standard_output_configuration(self._settings.rate_hz)
        ack = self._request(
            Mid.SET_OUTPUT_CONFIGURATION, mtdata2.encode_output_configuration(wanted), attempts=OTHER_ATTEMPTS
        )
        self._check_applied(wanted, ack.payload)
        self._request(Mid.GO_TO_MEASUREMENT, attempts=OTHER_ATTEMPTS)

    def _read_info(self) -> MtiInfo | None:
        try:
            device_id = int.from_bytes(self._request(Mid.REQ_DID).payload, "big")
            product = self._request(Mid.REQ_PRODUCT_CODE).payload.decode("ascii", "replace")
            fw = self._request(Mid.REQ_FW_REV).payload
        except ImuError as exc:
            # Identity is for diagnostics only; a device that streams correctly is still usable without it.
            _log.warning("%s: could not read the IMU's identity: %s", self._settings.port, exc)
            return None
        firmware = ".".join(str(b) for b in fw[:3]) if len(fw) >= 3 else fw.hex()
        return MtiInfo(device_id=device_id, product_code=product.strip(" \x00"), firmware=firmware)

    def _check_applied(self, wanted: mtdata2.OutputConfiguration, ack_payload: bytes) -> None:
        # The ack echoes the configuration the device adopted, which may be rounded to rates it supports.
        if not ack_payload:
            return
        try:
            applied = mtdata2.decode_output_configuration(ack_payload)
        except FrameError:
            return
        if applied != wanted:
            _log.warning(
                "%s: IMU adopted output configuration %s instead of %s",
                self._settings.port,
                [(f"0x{x:04X}", hz) for x, hz in applied],
                [(f"0x{x:04X}", hz) for x, hz in wanted],
            )

    def _request(self, mid: Mid, payload: bytes = b"", *, attempts: int = 1) -> Frame:
        """Send ``mid`` and wait for its acknowledgement, each attempt bounded by ``ack_timeout_s``."""
        ack = ACK[mid]
        timeout_s = self._settings.ack_timeout_s
        frame = build_frame(mid, payload)
        for _ in range(attempts):
            self._write(frame)
            deadline = time.monotonic() + timeout_s
            while (left_s := deadline - time.monotonic()) > 0:
                replies = self._receive(left_s)
                for i, reply in enumerate(replies):
                    if reply.mid == ack:
                        self._after_ack = replies[i + 1 :]
                        return reply
                    if reply.mid == Mid.ERROR:
                        code = f"0x{reply.payload[0]:02X}" if reply.payload else "(none)"
                        raise ImuDeviceError(f"{self._settings.port}: IMU answered {mid_name(mid)} with error {code}")
        raise ImuNoAnswer(
            f"{self._settings.port}: the IMU did not answer {mid_name(mid)} with {mid_name(ack)} within "
            f"{timeout_s:g} s ({attempts} attempt(s)); check the cable, power and baud rate ({self._settings.baudrate})"
        )

    def _receive(self, timeout_s: float) -> list[Frame]:
        """Frames completed by whatever arrives within ``timeout_s`` (waits in the kernel, not in a loop)."""
        ser = self._require_serial()
        with self._port_errors("reading"):
            ready, _, _ = select.select([ser.fileno()], [], [], timeout_s)
            if not ready:
                return []
            data = ser.read(max(1, ser.in_waiting))
        with self._lock:
            return self._parser.feed(data)

    def _write(self, data: bytes) -> None:
        ser = self._require_serial()
        with self._port_errors("writing"):
            ser.write(data)

    # --- streaming (reader thread) --------------------------------------------------------------------------

    def _read_loop(self) -> None:
        show_thread_name("goatd-imu")
        port = self._settings.port
        try:
            while not self._stop.is_set():
                try:
                    self._stream()
                except (OSError, termios.error) as exc:  # SerialException is an OSError; termios.error is not
                    if self._stop.is_set():
                        return
                    self._error = PortError(f"{port}: IMU link lost: {exc}")
                    self._lost_since_s = time.monotonic()
                    _log.error("%s; reopening", self._error)
                    self._reopen()
        except Exception as exc:
            # A bug here must not vanish with the thread: flag it so the daemon sees a dead IMU.
            self._error = ImuError(f"{port}: IMU reader stopped: {exc!r}")
            _log.exception("%s: IMU reader stopped", port)

    def _stream(self) -> None:
        fd = self._require_serial().fileno()  # pyserial leaves it non-blocking
        assert self._wake is not None  # made by start(), before the thread
        wake_fd = self._wake[0]
        poller = select.poll()
        poller.register(fd, select.POLLIN)
        poller.register(wake_fd, select.POLLIN)
        while not self._stop.is_set():
            # One wake-up per arrival, taking all of it: pyserial's read(n) would first return a lone byte.
            ready = {ready_fd for ready_fd, _ in poller.poll()}
            if wake_fd in ready:
                return
            try:
                chunk = os.read(fd, READ_BYTES)
            except BlockingIOError:  # woken for nothing after all (EINTR-like): not a lost link
                continue
            if not chunk:  # readable, yet nothing: what a tty whose device went away reports
                raise serial.SerialException(f"{self._settings.port}: readable but returned no data (unplugged?)")
            self._ingest(chunk, time.monotonic())
            self._reads += 1
            # A USB-serial adapter or a UART hands a frame over in pieces (each latency-timer period, each FIFO
            # fill): rather than wake for every one, sleep while the rest of the frame is on the wire. It cannot
            # be complete sooner, so the sample comes no later (bar the sleep's own overshoot, a tenth of a
            # millisecond); close() ends the sleep.
            rest_s = wire_time_s(self._parser.missing, self._settings.baudrate)
            if rest_s > MIN_WAIT_S:
                self._stop.wait(min(rest_s, self._max_wait_s))

    def _reopen(self) -> None:
        """Open and configure the port again until it works or close() is called (reader thread; the caller's
        configuration steps are safe here, as nothing else touches the port once streaming)."""
        self._release_port()
        wait_s = REOPEN_FIRST_S
        while not self._stop.wait(wait_s):
            try:
                self._bring_up()
            except DriverError as exc:
                _log.debug("%s: reopening failed: %s", self._settings.port, exc)
                wait_s = min(REOPEN_MAX_S, 2.0 * wait_s)
                continue
            gone_s = time.monotonic() - (self._lost_since_s or time.monotonic())
            _log.warning("%s: IMU back after %.1f s", self._settings.port, gone_s)
            self._reopens += 1
            self._error = None
            self._lost_since_s = None
            return

    def _ingest(self, chunk: bytes, t_s: float) -> None:
        with self._lock:
            self._publish(self._parser.feed(chunk), t_s)

    def _publish(self, frames: list[Frame], t_s: float) -> None:
        """Lock held."""
        for frame in frames:
            if frame.mid == Mid.MTDATA2:
                try:
                    data = mtdata2.decode(frame.payload)
                except FrameError as exc:
                    self._decode_errors += 1
                    _log.debug("%s: %s", self._settings.port, exc)
                    continue
                self._account(data.packet_counter, t_s)
                self._latest = _to_sample(data, t_s)
            elif frame.mid == Mid.ERROR:
                _log.warning("%s: IMU reported error %s while streaming", self._settings.port, frame.payload.hex())

    def _account(self, counter: int | None, t_s: float) -> None:
        self._frames += 1
        self._arrivals.append(t_s)
        if counter is None:
            return
        if self._last_counter is not None:
            step = (counter - self._last_counter) & 0xFFFF
            # A step in the upper half of the u16 range is a restart or reordering, not 30 000 lost samples.
            if 0 < step < 0x8000:
                self._counter_gaps += step - 1
        self._last_counter = counter

    def _measured_rate_hz(self, now_s: float) -> float:
        arrivals = self._arrivals
        while arrivals and arrivals[0] <= now_s - RATE_WINDOW_S:
            arrivals.popleft()
        if len(arrivals) < 2:
            return 0.0
        span_s = arrivals[-1] - arrivals[0]
        # Frames that came in one read share a timestamp; the span across the window smooths that out.
        return (len(arrivals) - 1) / span_s if span_s > 0 else len(arrivals) / RATE_WINDOW_S

    # --- plumbing -------------------------------------------------------------------------------------------

    def _require_serial(self) -> serial.Serial:
        if self._serial is None:
            raise RuntimeError("XsensMti is not started")
        return self._serial

    @contextmanager
    def _port_errors(self, action: str) -> Iterator[None]:
        try:
            yield
        except (OSError, termios.error) as exc:  # SerialException is an OSError; termios.error is not
            raise PortError(f"{self._settings.port}: {action} failed: {exc}") from exc

    def _release_port(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            with contextlib.suppress(OSError, termios.error):  # a vanished device can fail to close; nothing is left
                ser.close()


def _to_sample(data: mtdata2.MtData2, t_s: float) -> ImuSample:
    stf = data.sample_time_fine
    return ImuSample(
        t_s=t_s,
        packet_counter=-1 if data.packet_counter is None else data.packet_counter,
        sample_time_s=math.nan if stf is None else stf * mtdata2.SAMPLE_TIME_FINE_TICK_S,
        quaternion_wxyz=data.quaternion_wxyz or (math.nan, math.nan, math.nan, math.nan),
        acceleration_m_s2=data.acceleration_m_s2 or _NAN3,
        free_acceleration_m_s2=data.free_acceleration_m_s2 or _NAN3,
        rate_of_turn_rad_s=data.rate_of_turn_rad_s or _NAN3,
        status_word=0 if data.status_word is None else data.status_word,
    )
