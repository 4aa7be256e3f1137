"""An emulated Xsens MTi on a pseudo-terminal: the real Xbus bytes, paced like the real baud rate.

The emulator answers GoToConfig, SetOutputConfiguration, GoToMeasurement, Reset, ReqDID, ReqProductCode and
ReqFWRev; anything else gets Error 0x42 with code 0x04, as the device does. In measurement mode it streams
MTData2 on an absolute schedule t0 + k/rate. When a frame does not fit the wire before the next sample is due,
the samples that came due meanwhile are lost and the packet counter shows the gap, as on the device. It never
waits on a client that stops reading: bytes nobody reads are dropped, as a UART would.

Thread-safety: one server thread does all I/O. The fault-injection methods, ``received_mids()`` and the
read-only properties may be called from any thread.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import math
import os
import random
import struct
import termios
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from drivers.errors import FrameError, PortError
from drivers.fake.device import EmulatedDevice
from drivers.fake.pty import PtyPort
from drivers.wire import wire_time_s
from drivers.xsens import mtdata2
from drivers.xsens.messages import ERROR_INVALID_MESSAGE, ERROR_INVALID_PARAMETER, Mid
from drivers.xsens.mtdata2 import EVERY_PACKET_HZ, MtData2, OutputConfiguration, Quaternion, Vec3
from drivers.xsens.xbus import XbusParser, build_frame

_log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.81
"""The value the reference example frame carries for a level, still sensor."""
MAX_ITEM_RATE_HZ = 400
"""Highest output frequency the emulator accepts for an item (an MTi-300's orientation output limit)."""
STATUS_WORD = 0x3
"""Self-test passed, filter valid."""
DEVICE_ID = 0x0370_0E51
PRODUCT_CODE = b"MTi-300-EMU"
FIRMWARE_REV = bytes((1, 8, 2))
IDLE_WAIT_S = 0.05
"""Longest the server thread sleeps in the kernel between checks of stop/disconnect requests."""
UNREAD_LIMIT_BYTES = 2048
"""Above this many bytes waiting in the client's input queue, frames are dropped instead of queued."""
STOP_JOIN_S = 2.0
MAX_BURST_FRAMES = 64
"""Most frames sent back to back after the server thread was held up for long; older ones count as lost."""


@dataclass(frozen=True, slots=True)
class ImuTruth:
    """What the sensor experiences at one instant (before noise and bias)."""

    quaternion_wxyz: Quaternion
    """Orientation, sensor to ENU."""
    specific_force_m_s2: Vec3
    """Sensor frame, gravity included (level and still: (0, 0, +g))."""
    free_acceleration_m_s2: Vec3
    """ENU frame, gravity removed."""
    rate_of_turn_rad_s: Vec3
    """Sensor frame."""


def level_and_still(t_s: float) -> ImuTruth:
    """The default motion: sitting level on a table."""
    del t_s
    return ImuTruth((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, GRAVITY_M_S2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _default_output(rate_hz: float) -> OutputConfiguration:
    return mtdata2.standard_output_configuration(max(1, round(rate_hz)))


class FakeMti(EmulatedDevice):
    """An MTi behind :attr:`path`. Faults are one-shot: each affects the next frames, then streaming is clean."""

    def __init__(
        self,
        *,
        baudrate: int = 115200,
        rate_hz: float = 100.0,
        start_in_measurement: bool = True,
        motion: Callable[[float], ImuTruth] | None = None,
        accel_noise_m_s2: float = 0.005,
        gyro_noise_rad_s: float = 0.0005,
        gyro_bias_rad_s: Vec3 = (0.002, -0.001, 0.0005),
        seed: int | None = None,
        adapter_latency_s: float | None = None,
    ) -> None:
        """``rate_hz``: output rate until a SetOutputConfiguration changes it; ``motion(t_s)`` gives the truth
        at ``t_s`` seconds of device time; noise parameters are standard deviations; ``adapter_latency_s``: the
        client gets each frame in pieces, what crossed the wire in each such period (:class:`PtyPort`), as through
        a USB-serial adapter's latency timer; None: each frame whole."""
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self._port = PtyPort(baudrate, adapter_latency_s=adapter_latency_s)
        self.path = self._port.path
        self.baudrate = baudrate
        # A second descriptor on the client's side of the pty, only to ask how much it has left unread.
        self._probe_fd = os.open(self.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._motion = motion or level_and_still
        self._accel_noise_m_s2 = accel_noise_m_s2
        self._gyro_noise_rad_s = gyro_noise_rad_s
        self._gyro_bias_rad_s = gyro_bias_rad_s
        self._rng = random.Random(seed)
        self._parser = XbusParser()
        self._created_s = time.monotonic()

        self._lock = threading.Lock()  # guards everything below that other threads touch
        self._measuring = start_in_measurement
        self._rate_hz = float(rate_hz)
        self._output: OutputConfiguration = _default_output(rate_hz)
        self._divisors: tuple[tuple[int, int], ...] = ()
        self._counter = 0  # packet counter of the next sample
        self._received: list[int] = []
        self._garbage = bytearray()
        self._corrupt_next = 0
        self._mute_until_s = -math.inf
        self._frames_sent = 0
        self._samples_lost = 0
        self._disconnect_requested = False

        self._t0_s = 0.0
        self._stf_t0 = 0
        self._k = 0
        self._wire_free_s = 0.0  # when the device's wire goes idle (monotonic s, on the sample schedule)
        self._frame_s = 0.0  # wire time of one MTData2 frame of the current configuration
        self._pending: tuple[int, int] | None = None  # (sample index, counter) waiting for the wire
        self._apply_output(self._output)
        self._stop = threading.Event()
        self._disconnected = threading.Event()
        self._thread: threading.Thread | None = None

    # --- lifecycle ------------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("FakeMti.start() may be called once")
        if self._measuring:
            self._enter_measurement()
        self._thread = threading.Thread(target=self._serve, name=f"fake-mti:{self.path}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop serving and close the pty (a connected client's next read fails). Idempotent, bounded."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=STOP_JOIN_S)
        self._close_port()

    # --- state, for tests and tools -------------------------------------------------------------------------

    @property
    def measuring(self) -> bool:
        with self._lock:
            return self._measuring

    @property
    def output_configuration(self) -> OutputConfiguration:
        with self._lock:
            return self._output

    @property
    def rate_hz(self) -> float:
        """Packet rate the current output configuration asks for."""
        with self._lock:
            return self._rate_hz

    @property
    def frames_sent(self) -> int:
        with self._lock:
            return self._frames_sent

    @property
    def samples_lost(self) -> int:
        """Samples skipped because the wire was still busy (or the client was not reading)."""
        with self._lock:
            return self._samples_lost

    def received_mids(self) -> tuple[int, ...]:
        """MIDs of every valid message received, in order."""
        with self._lock:
            return tuple(self._received)

    # --- fault injection ------------------------------------------------------------------------------------

    def garbage_burst(self, n_bytes: int) -> None:
        """Send ``n_bytes`` random bytes before the next frame (line noise, a glitching adapter)."""
        with self._lock:
            self._garbage += self._rng.randbytes(n_bytes)

    def bad_checksums(self, count: int) -> None:
        """Corrupt the checksum of the next ``count`` frames."""
        with self._lock:
            self._corrupt_next += count

    def gap(self, n_samples: int) -> None:
        """Skip ``n_samples`` packet counter values, as if that many samples were lost inside the device."""
        with self._lock:
            self._counter = (self._counter + n_samples) & 0xFFFF

    def mute(self, seconds: float) -> None:
        """Send nothing for ``seconds`` from now (a loose connector, a device busy resetting): the samples of that
        window are lost, the packet counter runs on, and streaming resumes by itself."""
        if not seconds >= 0.0:
            raise ValueError(f"seconds must be >= 0, got {seconds}")
        with self._lock:
            self._mute_until_s = time.monotonic() + seconds

    def disconnect(self, timeout_s: float = STOP_JOIN_S) -> None:
        """Make the port go away, as when the USB cable is pulled; returns once it has. Not reversible."""
        with self._lock:
            self._disconnect_requested = True
        if self._thread is None or not self._thread.is_alive():
            self._close_port()
        else:
            # The server thread closes the pty itself, so no descriptor is closed under a select() in progress.
            self._disconnected.wait(timeout_s)

    def clear(self) -> None:
        """Cancel pending faults (garbage not yet sent, checksums not yet corrupted)."""
        with self._lock:
            self._garbage.clear()
            self._corrupt_next = 0
            self._mute_until_s = -math.inf

    # --- server thread --------------------------------------------------------------------------------------

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    if self._disconnect_requested:
                        break
                    due_in_s = self._next_due_s() - time.monotonic() if self._measuring else IDLE_WAIT_S
                data = self._port.read(min(max(due_in_s, 0.0), IDLE_WAIT_S))
                if data:
                    for frame in self._parser.feed(data):
                        self._handle(frame.mid, frame.payload)
                self._emit_due()
        except PortError:
            pass  # stop() or the client end vanished; either way there is nobody left to serve
        except Exception:
            # A failing motion hook must not leave a silent emulator that looks like a dead sensor.
            _log.exception("%s: MTi emulator stopped", self.path)
            raise
        finally:
            if self._disconnect_requested:
                self._close_port()
                self._disconnected.set()

    def _handle(self, mid: int, payload: bytes) -> None:
        with self._lock:
            self._received.append(mid)
            measuring = self._measuring
        if mid == Mid.GO_TO_CONFIG:
            with self._lock:
                self._measuring = False
            self._reply(Mid.GO_TO_CONFIG_ACK)
        elif mid in (Mid.GO_TO_MEASUREMENT, Mid.RESET):
            self._reply(Mid.GO_TO_MEASUREMENT_ACK if mid == Mid.GO_TO_MEASUREMENT else Mid.RESET_ACK)
            with self._lock:
                self._measuring = True
                self._enter_measurement()
        elif mid == Mid.SET_OUTPUT_CONFIGURATION:
            if measuring:
                self._reply(Mid.ERROR, bytes((ERROR_INVALID_MESSAGE,)))
                return
            try:
                config = self._validated(payload)
            except FrameError:
                self._reply(Mid.ERROR, bytes((ERROR_INVALID_PARAMETER,)))
                return
            with self._lock:
                self._apply_output(config)
            self._reply(Mid.SET_OUTPUT_CONFIGURATION_ACK, mtdata2.encode_output_configuration(config))
        elif mid == Mid.REQ_DID:
            self._reply(Mid.DEVICE_ID, struct.pack(">I", DEVICE_ID))
        elif mid == Mid.REQ_PRODUCT_CODE:
            self._reply(Mid.PRODUCT_CODE, PRODUCT_CODE)
        elif mid == Mid.REQ_FW_REV:
            self._reply(Mid.FIRMWARE_REV, FIRMWARE_REV)
        else:
            self._reply(Mid.ERROR, bytes((ERROR_INVALID_MESSAGE,)))

    @staticmethod
    def _validated(payload: bytes) -> OutputConfiguration:
        config = mtdata2.decode_output_configuration(payload)
        for xdi, hz in config:
            if not mtdata2.is_decoded(xdi) or not (1 <= hz <= MAX_ITEM_RATE_HZ or hz == EVERY_PACKET_HZ):
                raise FrameError(f"unsupported output 0x{xdi:04X} at {hz} Hz")
        return config

    def _reply(self, mid: int, payload: bytes = b"") -> None:
        frame = build_frame(mid, payload)
        with self._lock:
            self._wire_free_s = max(time.monotonic(), self._wire_free_s) + wire_time_s(len(frame), self.baudrate)
        self._port.write(frame)

    # --- streaming (lock held where noted) ------------------------------------------------------------------

    def _apply_output(self, config: OutputConfiguration) -> None:
        """Lock held. The packet rate is the fastest item's; slower items ride in every n-th packet."""
        self._output = config
        rates = [hz for _, hz in config if hz != EVERY_PACKET_HZ]
        if rates:
            self._rate_hz = float(max(rates))
        self._divisors = tuple(
            (xdi, 1 if hz == EVERY_PACKET_HZ else max(1, round(self._rate_hz / hz))) for xdi, hz in config
        )
        full = MtData2(0, 0, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0)
        frame = build_frame(Mid.MTDATA2, mtdata2.encode(full, [x for x, _ in config]))
        self._frame_s = wire_time_s(len(frame), self.baudrate)

    def _enter_measurement(self) -> None:
        """Lock held (or not yet shared). Restart the schedule now; the counters carry on."""
        now = time.monotonic()
        self._t0_s = now
        self._pending = None
        self._stf_t0 = round((now - self._created_s) / mtdata2.SAMPLE_TIME_FINE_TICK_S)
        self._k = 0

    def _next_due_s(self) -> float:
        """Lock held."""
        return self._t0_s + self._k / self._rate_hz

    def _emit_due(self) -> None:
        """Send the samples that came due, deciding on the device's own clock which ones the wire could carry.

        The device starts a frame when its sample is taken if the wire is idle; otherwise the sample waits in a
        one-frame transmit buffer, where a newer sample replaces it (the older is lost). Judging this by sample
        due times rather than by when this thread woke up means host scheduling delays lose nothing.
        """
        with self._lock:
            if not self._measuring or not self._divisors:
                return
            now = time.monotonic()
            if now < self._next_due_s():
                return
            newest = max(self._k, math.floor((now - self._t0_s) * self._rate_hz))
            send: list[tuple[int, int]] = []  # (sample index, packet counter)
            lost = 0
            for k in range(self._k, newest + 1):
                due_s = self._t0_s + k / self._rate_hz
                if self._pending is not None and self._wire_free_s <= due_s:
                    send.append(self._pending)
                    self._wire_free_s += self._frame_s
                    self._pending = None
                if self._pending is None and self._wire_free_s <= due_s:
                    send.append((k, self._counter))
                    self._wire_free_s = due_s + self._frame_s
                else:
                    lost += self._pending is not None
                    self._pending = (k, self._counter)
                self._counter = (self._counter + 1) & 0xFFFF
            self._k = newest + 1
            lost += max(0, len(send) - MAX_BURST_FRAMES)
            samples = []
            for k, counter in send[-MAX_BURST_FRAMES:]:
                t_s = k / self._rate_hz
                stf = (self._stf_t0 + round(t_s / mtdata2.SAMPLE_TIME_FINE_TICK_S)) & 0xFFFF_FFFF
                xdis = [xdi for xdi, div in self._divisors if k % div == 0]
                corrupt = self._corrupt_next > 0
                self._corrupt_next -= corrupt
                samples.append((t_s, counter, stf, xdis, corrupt))
            if now < self._mute_until_s:
                self._samples_lost += lost + len(samples)
                self._pending = None
                return
            wire = bytearray(self._garbage)
            self._garbage.clear()
        for t_s, counter, stf, xdis, corrupt in samples:
            frame = build_frame(Mid.MTDATA2, mtdata2.encode(self._measure(t_s, counter, stf), xdis))
            wire += (frame[:-1] + bytes((frame[-1] ^ 0x5A,))) if corrupt else frame
        sent = self._client_unread() <= UNREAD_LIMIT_BYTES
        if sent and wire:
            self._port.write(bytes(wire))  # paced: returns when the bytes would have left the wire
        with self._lock:
            self._samples_lost += lost + (0 if sent else len(samples))
            self._frames_sent += len(samples) if sent else 0

    def _measure(self, t_s: float, counter: int, stf: int) -> MtData2:
        """What the sensor reports for the truth at ``t_s``: noise on the inertial channels, a gyro bias."""
        truth = self._motion(t_s)
        gauss = self._rng.gauss
        an, gn, bias = self._accel_noise_m_s2, self._gyro_noise_rad_s, self._gyro_bias_rad_s
        accel_noise = (gauss(0.0, an), gauss(0.0, an), gauss(0.0, an))
        # The filter's free acceleration inherits the accelerometer's noise (rotated; same spread).
        return MtData2(
            packet_counter=counter,
            sample_time_fine=stf,
            quaternion_wxyz=truth.quaternion_wxyz,
            acceleration_m_s2=_add(truth.specific_force_m_s2, accel_noise),
            free_acceleration_m_s2=_add(truth.free_acceleration_m_s2, accel_noise),
            rate_of_turn_rad_s=_add(
                truth.rate_of_turn_rad_s, _add(bias, (gauss(0.0, gn), gauss(0.0, gn), gauss(0.0, gn)))
            ),
            status_word=STATUS_WORD,
        )

    def _client_unread(self) -> int:
        try:
            buf = fcntl.ioctl(self._probe_fd, termios.FIONREAD, b"\0\0\0\0")
        except OSError:
            return 0
        return int(struct.unpack("i", buf)[0])

    def _close_port(self) -> None:
        self._port.close()
        if self._probe_fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self._probe_fd)
            self._probe_fd = -1


def _add(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
