"""Serial-line arithmetic shared by the drivers and the emulators."""

from __future__ import annotations

BITS_PER_BYTE = 10
"""Start bit, 8 data bits, stop bit: 8N1 framing, what both the Dynamixel bus and the MTi use."""


def wire_time_s(n_bytes: int, baudrate: int) -> float:
    """Seconds ``n_bytes`` occupy a serial line at ``baudrate`` bit/s."""
    return n_bytes * BITS_PER_BYTE / baudrate
