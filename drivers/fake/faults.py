"""Fault injection and traffic counters for the emulated motor bus.

Both are thread-safe: a test or the bench calls them while the bus thread serves the port.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable

from drivers.dynamixel.control_table import Instruction

_INSTRUCTION_NAMES = {i.value: i.name for i in Instruction}


class FaultInjector:
    """Misbehaviour the emulated bus applies to its replies, per motor, until :meth:`clear`.

    A hardware error is different: it is motor state (register 70), set through here but cleared only by a
    Reboot instruction, as on the real motor.
    """

    def __init__(self, on_hardware_error: Callable[[int, int], None], on_disconnect: Callable[[], None]) -> None:
        self._lock = threading.Lock()
        self._silent: set[int] = set()
        self._corrupt: Counter[int] = Counter()
        self._corrupt_until_s: dict[int, float] = {}
        self._delay_s: dict[int, float] = {}
        self._strays: list[tuple[int, int]] = []
        self._on_hardware_error = on_hardware_error
        self._on_disconnect = on_disconnect

    def silence(self, motor_id: int, silent: bool = True) -> None:
        """The motor still obeys what it receives but sends nothing back (a broken TX line)."""
        with self._lock:
            if silent:
                self._silent.add(motor_id)
            else:
                self._silent.discard(motor_id)

    def corrupt_crc(self, motor_id: int, count: int = 1) -> None:
        """The next ``count`` replies involving the motor carry a wrong CRC.

        A Fast Sync/Bulk Read reply is one packet shared by every motor, so it is corrupt as a whole.
        """
        with self._lock:
            self._corrupt[motor_id] += count

    def corrupt_crc_for(self, motor_id: int, seconds: float) -> None:
        """Every reply involving the motor carries a wrong CRC for the next ``seconds`` (a noise burst on the
        line, whatever is asked meanwhile); 0 ends it."""
        with self._lock:
            if seconds > 0.0:
                self._corrupt_until_s[motor_id] = time.monotonic() + seconds
            else:
                self._corrupt_until_s.pop(motor_id, None)

    def delay_replies(self, motor_id: int, seconds: float) -> None:
        """The motor answers ``seconds`` later than its Return Delay Time; 0 restores it."""
        with self._lock:
            if seconds > 0.0:
                self._delay_s[motor_id] = seconds
            else:
                self._delay_s.pop(motor_id, None)

    def stray_replies(self, from_id: int, count: int = 1) -> None:
        """Before the next reply of any motor, the bus sends ``count`` stray status packets from ``from_id``
        (well-formed ping replies, as late answers to earlier requests would be), all at once: a large ``count``
        stands for a babbling device whose packets queued up in the adapter while the host was held up."""
        with self._lock:
            self._strays.append((from_id, count))

    def set_hardware_error(self, motor_id: int, bits: int) -> None:
        """Raise Hardware Error Status bits (register 70): torque drops and stays off until a Reboot."""
        self._on_hardware_error(motor_id, bits)

    def disconnect(self) -> None:
        """Close the pseudo-terminal, as when the USB adapter is unplugged: the client's port goes away."""
        self._on_disconnect()

    def clear(self) -> None:
        """Forget silence, corruption, delays and pending strays (hardware errors stay until the motor is rebooted)."""
        with self._lock:
            self._silent.clear()
            self._corrupt.clear()
            self._corrupt_until_s.clear()
            self._delay_s.clear()
            self._strays.clear()

    # --- used by the bus -----------------------------------------------------------------------------------

    def is_silent(self, motor_id: int) -> bool:
        with self._lock:
            return motor_id in self._silent

    def take_corruption(self, motor_id: int) -> bool:
        """Whether this reply of the motor is to be corrupted (uses up one of its pending corruptions, unless a
        burst of :meth:`corrupt_crc_for` is on)."""
        with self._lock:
            if time.monotonic() < self._corrupt_until_s.get(motor_id, -math.inf):
                return True
            if self._corrupt[motor_id] <= 0:
                return False
            self._corrupt[motor_id] -= 1
            return True

    def take_strays(self) -> list[tuple[int, int]]:
        """The stray packets to send before the next reply, as (from ID, count); uses them up."""
        with self._lock:
            strays, self._strays = self._strays, []
            return strays

    def extra_delay_s(self, motor_id: int) -> float:
        with self._lock:
            return self._delay_s.get(motor_id, 0.0)


class InstructionCounter:
    """Instruction packets received (valid CRC, any ID), by instruction name, and frames that failed to decode.

    ``counts()["FAST_SYNC_READ"]`` reads one total; a name never seen reads 0.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()
        self._frame_errors = 0
        self._superseded = 0

    def __call__(self) -> Counter[str]:
        """A snapshot of the counts."""
        with self._lock:
            return Counter(self._counts)

    @property
    def frame_errors(self) -> int:
        """Received frames that were garbage, truncated or failed their CRC (the motors ignored them)."""
        with self._lock:
            return self._frame_errors

    @property
    def superseded(self) -> int:
        """Requests carried out but not answered because the client had already sent the next instruction
        (the serving thread was late; see :mod:`drivers.fake.xm430`)."""
        with self._lock:
            return self._superseded

    def add(self, instruction: int) -> None:
        name = _INSTRUCTION_NAMES.get(instruction, f"0x{instruction:02X}")
        with self._lock:
            self._counts[name] += 1

    def add_frame_error(self) -> None:
        with self._lock:
            self._frame_errors += 1

    def add_superseded(self) -> None:
        with self._lock:
            self._superseded += 1

    def reset(self) -> None:
        with self._lock:
            self._counts.clear()
            self._frame_errors = 0
            self._superseded = 0
