"""A device that is gone: when it went, when to try opening it again, and when to give up.

The scheduler keeps one :class:`Reconnect` for the motor bus (the IMU driver reopens its own port on its reader
thread). It decides nothing about the wheels (they are held while the bus is gone) and does no I/O; it is times
and counts, on the loop's clock, so a test drives it with made-up times.

Back-off: the first attempt right away, then ``first_s``, doubling to ``max_s``. A USB adapter that is re-plugged
comes back within about a second; one that does not come back is not helped by hammering it. After ``give_up_s``
gone the daemon exits non-zero with the reason, and systemd (``Restart=on-failure``) restarts it: a fresh process
brings everything up from the start, which is the one recovery left once reopening the port has not worked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

FIRST_BACKOFF_S: Final = 0.1
MAX_BACKOFF_S: Final = 2.0


@dataclass(slots=True)
class Reconnect:
    """One device's loss and recovery (times: the loop's monotonic seconds)."""

    give_up_s: float
    """Gone this long: the daemon gives up (daemon.device_lost_exit_s)."""
    first_s: float = FIRST_BACKOFF_S
    max_s: float = MAX_BACKOFF_S
    since_s: float | None = None
    """When the device was lost; None while it works."""
    reason: str | None = None
    """The error that lost it, then the latest failed attempt's."""
    attempts: int = 0
    """Attempts to open it since it was lost."""
    reopened: int = 0
    """Times it came back since start."""
    _next_s: float = -math.inf
    _backoff_s: float = 0.0

    @property
    def lost(self) -> bool:
        return self.since_s is not None

    def lose(self, now_s: float, reason: str) -> None:
        """The device failed as a device (its port vanished, not a lost reply): the first attempt is due now."""
        if self.since_s is None:
            self.since_s = now_s
            self.attempts = 0
            self._backoff_s = self.first_s
            self._next_s = now_s
        self.reason = reason

    def due(self, now_s: float) -> bool:
        """Whether an attempt to open it may start now."""
        return self.since_s is not None and now_s >= self._next_s

    def attempt_failed(self, now_s: float, reason: str) -> None:
        self.attempts += 1
        self.reason = reason
        self._next_s = now_s + self._backoff_s
        self._backoff_s = min(self.max_s, 2.0 * self._backoff_s)

    def recovered(self, now_s: float) -> float:
        """It works again; returns how long it was gone (s)."""
        gone_s = self.gone_s(now_s)
        self.since_s = None
        self.reason = None
        self.reopened += 1
        return gone_s

    def expired(self, now_s: float) -> bool:
        """Gone longer than ``give_up_s``."""
        return self.since_s is not None and now_s - self.since_s > self.give_up_s

    def gone_s(self, now_s: float) -> float:
        return 0.0 if self.since_s is None else now_s - self.since_s
