"""SCHED_FIFO for the control loop's thread: taken where the system allows it, a refusal reported, never fatal."""

from __future__ import annotations

import errno
import os
import threading

import pytest

from goatd.daemon.realtime import enter_realtime


def _in_a_thread(priority: int) -> tuple[str, int, int]:
    """enter_realtime on a throwaway thread (the test process keeps its scheduling): what it said, and the
    policy of that thread and of a thread it started afterwards."""
    got: list[tuple[str, int, int]] = []

    def body() -> None:
        text = enter_realtime(priority)
        child: list[int] = []
        t = threading.Thread(target=lambda: child.append(os.sched_getscheduler(0)))
        t.start()
        t.join()
        got.append((text, os.sched_getscheduler(0), child[0]))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join(timeout=5)
    return got[0]


def test_priority_zero_leaves_normal_scheduling() -> None:
    text, policy, _ = _in_a_thread(0)
    assert policy == os.SCHED_OTHER and "normal scheduling" in text


def test_fifo_where_allowed_and_threads_started_later_inherit_it() -> None:
    text, policy, child = _in_a_thread(10)
    if text.startswith("normal scheduling"):
        assert policy == os.SCHED_OTHER and "refused" in text  # no CAP_SYS_NICE, no RLIMIT_RTPRIO here
    else:
        assert text == "SCHED_FIFO priority 10"
        assert policy == child == os.SCHED_FIFO
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # only the calling thread


def test_a_refusal_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(pid: int, policy: int, param: object) -> None:
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    text = enter_realtime(20)
    assert text.startswith("normal scheduling (SCHED_FIFO 20 refused: EPERM; RLIMIT_RTPRIO ")
