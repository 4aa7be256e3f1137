"""``diag.process``: the daemon's memory, Python's share of it and its threads."""

from __future__ import annotations

import threading
import time
import tracemalloc

from goatd.daemon.process import process_stats, rss_kb


def test_rss_is_this_process_resident_memory_in_kb() -> None:
    with open("/proc/self/status") as status:
        vmrss = next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))
    assert abs(rss_kb() - vmrss) < 0.1 * vmrss + 4096  # type: ignore[operator]


def test_python_blocks_follow_python_allocations() -> None:
    before = process_stats()["py_blocks"]
    held = [object() for _ in range(50_000)]
    assert process_stats()["py_blocks"] >= before + 40_000
    del held


def test_threads_counted_and_tracing_reported_only_when_on() -> None:
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        stats = process_stats()
        assert stats["threads"] >= 2
    finally:
        stop.set()
        worker.join()
    was_tracing = tracemalloc.is_tracing()
    if not was_tracing:
        assert process_stats()["traced_kb"] is None
        tracemalloc.start()
    try:
        held = bytearray(2_000_000)
        assert process_stats()["traced_kb"] >= 1900
        del held
    finally:
        if not was_tracing:
            tracemalloc.stop()


def test_the_monitor_samples_and_trims_on_its_own_thread_at_normal_priority_and_stops() -> None:
    import os

    from goatd.daemon.process import ProcessMonitor

    monitor = ProcessMonitor(sample_every_s=0.02, trim_every_s=0.05)
    monitor.start()
    deadline = time.monotonic() + 10.0
    while monitor.trims < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    thread = next(t for t in threading.enumerate() if t.name == "goatd-process-monitor")
    assert thread.native_id is not None and os.sched_getscheduler(thread.native_id) == os.SCHED_OTHER
    monitor.stop()
    assert monitor.trims >= 2 and monitor.last_trim_s is not None and monitor.last_trim_s >= 0.0
    latest = monitor.latest
    assert latest["rss_kb"] > 0 and latest["heap_trims"] >= 1
    assert not any(t.name == "goatd-process-monitor" for t in threading.enumerate())
