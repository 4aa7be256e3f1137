"""CPU time from /proc, per process and per thread, for the benchmarks that measure another process or thread.

Resolution is the kernel's clock tick (``SC_CLK_TCK``, 10 ms here): a figure needs a window of seconds.
"""

from __future__ import annotations

import os
from pathlib import Path


def _stat_cpu_s(stat: Path) -> float:
    """User + system seconds from a /proc stat file (a process's or one thread's)."""
    fields = stat.read_text().rsplit(")", 1)[1].split()
    utime, stime = int(fields[11]), int(fields[12])
    return (utime + stime) / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    return _stat_cpu_s(Path(f"/proc/{pid}/stat"))


def threads_cpu_s(pid: int) -> dict[str, float]:
    """User + system seconds per thread name (the daemon names its own: goatd.base.threadname), threads of one
    name summed; the main thread, which runs the loop, as "loop"."""
    by_name: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = "loop" if task.name == str(pid) else (task / "comm").read_text().strip()
            by_name[name] = by_name.get(name, 0.0) + _stat_cpu_s(task / "stat")
        except OSError:  # the thread ended meanwhile
            continue
    return by_name
