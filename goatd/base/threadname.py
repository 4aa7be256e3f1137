"""The calling thread's name where the kernel shows it: ``top -H``, ``ps -L``, ``/proc/<pid>/task/*/comm``.

CPython 3.11 names its threads for Python only, so on the robot every thread of the daemon reads "python" to the
system's tools, and a thread that burns CPU cannot be told from the others. Linux keeps 15 bytes of a name per
thread (``prctl(PR_SET_NAME)``); elsewhere, or if the call is refused, nothing happens: a name is a convenience,
never a reason to fail.
"""

from __future__ import annotations

import ctypes
import sys
import threading
from typing import Final

PR_SET_NAME: Final = 15
COMM_BYTES: Final = 15
"""What the kernel keeps of a thread's name (TASK_COMM_LEN, 16, less the terminating NUL)."""


def show_thread_name(name: str | None = None) -> None:
    """Give the calling OS thread ``name`` (default: its Python name), cut to :data:`COMM_BYTES` bytes."""
    if not sys.platform.startswith("linux"):
        return
    text = threading.current_thread().name if name is None else name
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_NAME, text.encode("utf-8", "replace")[:COMM_BYTES], 0, 0, 0)
    except (OSError, AttributeError):
        return
