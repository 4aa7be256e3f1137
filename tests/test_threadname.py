"""Thread names the system's tools see (goatd.base.threadname): what ``top -H`` shows of the daemon's threads."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import pytest

from goatd.base.threadname import COMM_BYTES, show_thread_name

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="thread names in /proc are Linux's")


def _comm_of_a_thread(name: str | None, python_name: str = "python-side") -> str:
    seen: list[str] = []

    def body() -> None:
        show_thread_name(name)
        seen.append(Path(f"/proc/self/task/{threading.get_native_id()}/comm").read_text().strip())

    thread = threading.Thread(target=body, name=python_name)
    thread.start()
    thread.join(timeout=5.0)
    assert seen, "the thread did not run"
    return seen[0]


def test_a_thread_is_shown_by_the_name_it_gives_and_by_its_python_name_by_default() -> None:
    assert _comm_of_a_thread("goatd-imu") == "goatd-imu"
    assert _comm_of_a_thread(None, python_name="goatd-bus_0") == "goatd-bus_0"


def test_a_long_name_is_cut_to_what_the_kernel_keeps() -> None:
    assert _comm_of_a_thread("goatd-process-monitor") == "goatd-process-monitor"[:COMM_BYTES]
