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
import tracemalloc
from pathlib import Path
from typing import Any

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
    ``malloc_heap_kb`` (see :func:`malloc_kb`)."""
    traced = tracemalloc.get_traced_memory()[0] // 1024 if tracemalloc.is_tracing() else None
    heap = malloc_kb()
    return {
        "rss_kb": rss_kb(),
        "py_blocks": sys.getallocatedblocks(),
        "threads": threading.active_count(),
        "traced_kb": traced,
        "malloc_in_use_kb": None if heap is None else heap[0],
        "malloc_heap_kb": None if heap is None else heap[1],
    }
