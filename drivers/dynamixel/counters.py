"""Link-health counters of the motor bus, for the daemon's diagnostics."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


@dataclass(slots=True)
class BusCounters:
    """Totals since the bus was created; plain integers, updated on the bus thread only."""

    transactions: int = 0
    """Instruction packets sent (every ping, read, write, sync read/write and reboot)."""
    retries: int = 0
    """Extra attempts of a failed per-tick read."""
    errors: Counter[str] = field(default_factory=Counter)
    """Failed transactions by error class name (MotorNoReply, MotorCorruptReply, ...)."""
    fast_to_sync_fallbacks: int = 0
    """Times the per-tick read switched from Fast Sync Read to Sync Read."""
    watchdog_rearms: int = 0
    """Times a tripped Bus Watchdog was found and re-armed."""

    def snapshot(self) -> dict[str, object]:
        """A copy safe to hand to another thread (e.g. for telemetry)."""
        return {
            "transactions": self.transactions,
            "retries": self.retries,
            "errors": dict(self.errors),
            "fast_to_sync_fallbacks": self.fast_to_sync_fallbacks,
            "watchdog_rearms": self.watchdog_rearms,
        }
