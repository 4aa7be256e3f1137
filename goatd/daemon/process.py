"""The daemon's own footprint, for ``diag.process``: resident memory beside the Python heap and the C heap, so a
slow growth on the robot can be told apart as Python objects (``py_blocks``, ``traced_kb``), native allocations
(``malloc_in_use_kb``: what glibc's malloc has handed out and not had back, Rust's zenoh and torch included) or the
allocator's own holding (``malloc_heap_kb`` growing while ``malloc_in_use_kb`` does not: fragmentation).

Cheap enough for 1 Hz: one read of ``/proc/self/statm`` and counters Python keeps anyway. ``traced_kb`` is
``None`` unless the daemon runs under ``PYTHONTRACEMALLOC`` (which slows every allocation: a diagnosis, not a
default).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any, Final

from goatd.base.threadname import show_thread_name

_PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024
_STATM = Path("/proc/self/statm")


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]  # fmt: skip


def _mallinfo2() -> Any:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        function = libc.mallinfo2  # glibc >= 2.33 (Debian 12, Raspberry Pi OS bookworm)
    except (OSError, AttributeError):
        return None
    function.restype = _Mallinfo2
    return function


_MALLINFO2 = _mallinfo2()
TRIM_INTERVAL_S: Final = 30.0


def _malloc_trim() -> Any:
    try:
        function = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None
    function.argtypes, function.restype = [ctypes.c_size_t], ctypes.c_int
    return function


class ProcessMonitor:
    """The daemon's footprint, sampled on a thread of its own at normal priority: :attr:`latest` (what
    ``diag.process`` shows) every ``sample_every_s``, and the C heap's free pages handed back to the kernel every
    ``trim_every_s`` (glibc's ``malloc_trim(0)``).

    Why the trim: in the hour's soak the daemon's RSS grew 2.9 MB while neither Python's objects nor what malloc
    had handed out did: glibc kept the pages of freed blocks (zenoh's buffers, torch's temporaries, the bus
    thread's) in its arenas. Why a thread of its own: ``mallinfo2`` and ``malloc_trim`` take each arena's lock,
    and a ``malloc`` on the tick thread would wait behind them. Start it before the loop enters SCHED_FIFO, so
    that it keeps normal scheduling (threads inherit their creator's). A trim takes ~0.2 ms here.
    """

    def __init__(self, sample_every_s: float = 1.0, trim_every_s: float = TRIM_INTERVAL_S) -> None:
        self.sample_every_s, self.trim_every_s = sample_every_s, trim_every_s
        self.trims = 0
        self.last_trim_s: float | None = None
        """How long the latest trim took."""
        self._trim = _malloc_trim()
        self.latest: dict[str, Any] = process_stats()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="goatd-process-monitor", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        show_thread_name("goatd-monitor")
        next_trim = time.monotonic() + self.trim_every_s
        while not self._stop.wait(self.sample_every_s):
            if self._trim is not None and time.monotonic() >= next_trim:
                started = time.perf_counter()
                self._trim(0)
                self.last_trim_s = time.perf_counter() - started
                self.trims += 1
                next_trim += self.trim_every_s
            # One assignment: the tick thread reads whichever dict is there.
            self.latest = {**process_stats(), "heap_trims": self.trims, "heap_trim_s": self.last_trim_s}


def malloc_kb() -> tuple[int, int] | None:
    """(in use, held) by glibc's malloc in kB: ``uordblks + hblkhd`` and ``arena + hblkhd`` of ``mallinfo2()``
    (main arena and mmapped blocks; glibc sums every arena into them). ``None`` without glibc >= 2.33."""
    if _MALLINFO2 is None:
        return None
    info = _MALLINFO2()
    return (info.uordblks + info.hblkhd) // 1024, (info.arena + info.hblkhd) // 1024


def rss_kb() -> int | None:
    """Resident set size in kB (``None`` where ``/proc`` is not there)."""
    try:
        return int(_STATM.read_text().split()[1]) * _PAGE_KB
    except (OSError, IndexError, ValueError):
        return None


def process_stats() -> dict[str, Any]:
    """``rss_kb``; ``py_blocks`` (memory blocks Python's allocator holds); ``threads`` (Python threads alive);
    ``traced_kb`` (bytes tracemalloc sees allocated, in kB) when tracing; ``malloc_in_use_kb`` and
    ``malloc_heap_kb`` (see :func:`malloc_kb`); ``heap_trims`` and ``heap_trim_s`` (:class:`ProcessMonitor`'s
    count and its latest duration; ``None`` here)."""
    traced = tracemalloc.get_traced_memory()[0] // 1024 if tracemalloc.is_tracing() else None
    heap = malloc_kb()
    return {
        "rss_kb": rss_kb(),
        "py_blocks": sys.getallocatedblocks(),
        "threads": threading.active_count(),
        "traced_kb": traced,
        "malloc_in_use_kb": None if heap is None else heap[0],
        "malloc_heap_kb": None if heap is None else heap[1],
        "heap_trims": None,
        "heap_trim_s": None,
    }
