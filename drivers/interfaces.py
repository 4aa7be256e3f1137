"""The two hardware interfaces everything above the drivers depends on: a motor bus and an IMU.

Readings are in SI units and carry ``time.monotonic()`` timestamps. Motor units (0.229 rpm, 2.69 mA, pulses)
never cross this line: they live inside the driver that speaks to the motors.

Conventions shared by every implementation:

* wheel order is :data:`~goatd.base.layout.WHEELS` (front-left, rear-left, rear-right, front-right); winch
  order is :data:`~goatd.base.layout.WINCHES`;
* a wheel's velocity is the ground speed of its rim in m/s, positive when it drives the robot forward
  (the per-wheel direction sign is applied inside the driver); its current is signed the same way;
* a winch reports the tendon length in m, growing as tendon is paid out.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from drivers.errors import DriverError

# --- motor bus ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class WheelState:
    velocity_m_s: float
    """Rim ground speed, forward positive."""
    current_a: float
    """Motor current, forward-driving positive."""


@dataclass(frozen=True, slots=True)
class WinchState:
    tendon_length_m: float
    """Tendon length from spool radius x angle relative to the calibrated zero."""
    tendon_rate_m_s: float
    """Rate of change of the tendon length."""
    current_a: float


@dataclass(frozen=True, slots=True)
class MotorSample:
    """One read transaction of every motor on the bus.

    A motor with a hardware error (overheating, overload, ...) has dropped its torque but still reports its
    state: its readings are here like every other motor's, and ``hardware_errors`` says which motors are faulted
    and why. A read fails only when some motor's state could not be read at all.
    """

    t_s: float
    """time.monotonic() when the reply was complete."""
    wheels: tuple[WheelState, ...]
    """In WHEELS order."""
    winches: tuple[WinchState, ...]
    """In WINCHES order."""
    hardware_errors: tuple[tuple[int, tuple[str, ...]], ...] = ()
    """(motor ID, names of its Hardware Error Status bits) for each motor reporting a hardware error, in bus
    order; empty when all are healthy. A faulted motor stays faulted (torque off) until it is rebooted."""


@dataclass(frozen=True, slots=True)
class MotorHealth:
    """Slow-changing condition of one motor, read outside the control transaction (diagnostics, bring-up)."""

    motor_id: int
    name: str
    """Role on the robot: a WHEELS or WINCHES entry, prefixed 'wheel.' or 'winch.'."""
    temperature_c: float
    input_voltage_v: float
    hardware_error: tuple[str, ...]
    """Names of the Hardware Error Status bits set; empty when healthy."""


class MotorBus(ABC):
    """The wheel and winch motors of one robot.

    Synchronous by design: one transaction takes about a millisecond on the wire, and the daemon keeps all bus
    I/O on one worker thread so the event loop never waits on a serial port.
    """

    @abstractmethod
    def open(self) -> None:
        """Bring the bus up: find every configured motor, configure it with torque off, then enable torque."""

    @abstractmethod
    def read(self) -> MotorSample:
        """Read every motor in one bus transaction (retries inside, bounded by a time budget). A motor's hardware
        error does not fail the read: it is reported in :attr:`MotorSample.hardware_errors`."""

    @abstractmethod
    def write_wheels(self, velocities_m_s: Sequence[float]) -> None:
        """Set the four wheels' goal velocities (WHEELS order, forward positive) in one bus transaction.

        Speeds beyond the motors' limit are clamped to it. A wrong count or a non-finite value raises
        :class:`drivers.errors.CommandError` after every wheel's goal has been set to zero."""

    @abstractmethod
    def write_winches(self, tendon_lengths_m: Sequence[float]) -> None:
        """Set both winches' goal tendon lengths (WINCHES order). A wrong count or a non-finite value raises
        :class:`drivers.errors.CommandError` and changes no goal."""

    @abstractmethod
    def health(self, motor_ids: Sequence[int] | None = None) -> tuple[MotorHealth, ...]:
        """Temperature, voltage and hardware error of these motors (default: every one), in bus order; a few
        transactions per motor, so not for every tick, and a loop asks for one motor at a time."""

    @abstractmethod
    def reboot(self, motor_id: int) -> None:
        """Reboot one motor (clears a hardware error) and configure it again."""

    @abstractmethod
    def close(self) -> None:
        """Stop the wheels, release wheel torque (winches per configuration) and release the port. Idempotent."""

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


# --- IMU ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU measurement, in the sensor frame."""

    t_s: float
    """time.monotonic() when the frame was received."""
    packet_counter: int
    sample_time_s: float
    """The device's own sample clock (SampleTimeFine), seconds; wraps with the device counter."""
    quaternion_wxyz: tuple[float, float, float, float]
    """Orientation, sensor to ENU."""
    acceleration_m_s2: tuple[float, float, float]
    """Specific force including gravity: level and still reads about (0, 0, +9.81)."""
    free_acceleration_m_s2: tuple[float, float, float]
    """Acceleration with gravity removed, in the ENU frame as the device reports it."""
    rate_of_turn_rad_s: tuple[float, float, float]
    status_word: int

    @property
    def gravity_direction(self) -> tuple[float, float, float]:
        """Unit vector of gravity in the sensor frame, from the orientation quaternion."""
        w, x, y, z = self.quaternion_wxyz
        norm2 = w * w + x * x + y * y + z * z
        if not norm2 > 0.0:
            return (math.nan, math.nan, math.nan)
        s = 2.0 / norm2
        # Third row of the sensor->ENU rotation matrix is the world's up axis seen in the sensor frame.
        up = (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y))
        return (-up[0], -up[1], -up[2])


@dataclass(frozen=True, slots=True)
class ImuStats:
    """Link health counters since the driver started."""

    frames: int
    bad_checksums: int
    resyncs: int
    """Times the parser skipped bytes to find the next frame start."""
    counter_gaps: int
    """Samples missing according to the packet counter."""
    rate_hz: float
    """Measured sample rate over the recent past."""
    reopens: int = 0
    """Times the driver reopened its device after losing it."""
    reads: int = 0
    """Reads that brought bytes: the reader's wake-ups, a few per frame where the adapter splits frames."""


class Imu(ABC):
    """An IMU streaming samples in the background; reading the latest one never blocks."""

    @abstractmethod
    def start(self) -> None:
        """Open the port, configure the device (blocking, bounded by timeouts), and start streaming."""

    @abstractmethod
    def latest(self) -> ImuSample | None:
        """The newest sample, or None before the first one. Never blocks."""

    @property
    def lost_since_s(self) -> float | None:
        """When the device was lost (monotonic s: its port vanished) while the driver tries to reopen it; None
        while it streams, or for a driver that cannot lose its device."""
        return None

    @property
    def error(self) -> DriverError | None:
        """Why the device is lost or stopped streaming; None while healthy."""
        return None

    def age_s(self, now_s: float | None = None) -> float:
        """Seconds since the newest sample arrived (inf before the first)."""
        sample = self.latest()
        if sample is None:
            return math.inf
        return (time.monotonic() if now_s is None else now_s) - sample.t_s

    @abstractmethod
    def stats(self) -> ImuStats:
        """Counters of the link's health."""

    @abstractmethod
    def close(self) -> None:
        """Stop streaming and release the port. Idempotent."""

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
