"""Link-health counters of the motor bus, for the daemon's diagnostics."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


@dataclass(slots=True)
class BusCounters:
    """Totals since the bus was created; plain values, updated on the bus thread only."""

    transactions: int = 0
    """Instruction packets sent (every ping, read, write, sync read/write and reboot)."""
    retries: int = 0
    """Extra attempts of a failed transaction (per-tick read, or a single-motor one during bring-up and recovery)."""
    errors: Counter[str] = field(default_factory=Counter)
    """Failed transactions by error class name (MotorNoReply, MotorCorruptReply, ...)."""
    fast_to_sync_fallbacks: int = 0
    """Times the per-tick read switched from Fast Sync Read to Sync Read."""
    watchdog_rearms: int = 0
    """Times a tripped Bus Watchdog was found and re-armed."""
    resyncs: int = 0
    """Times the link flushed its input and waited for a quiet line after a lost or garbled reply."""
    stray_packets: int = 0
    """Status packets received that answered nothing asked for (late replies, another motor's) and were dropped."""
    silent_motors: frozenset[int] = frozenset()
    """Motors the bus currently takes to be silent (no reply to the per-tick read); empty when all answer."""

    def snapshot(self) -> dict[str, object]:
        """A copy safe to hand to another thread (e.g. for telemetry)."""
        return {
            "transactions": self.transactions,
            "retries": self.retries,
            "errors": dict(self.errors),
            "fast_to_sync_fallbacks": self.fast_to_sync_fallbacks,
            "watchdog_rearms": self.watchdog_rearms,
            "resyncs": self.resyncs,
            "stray_packets": self.stray_packets,
            "silent_motors": sorted(self.silent_motors),
        }
