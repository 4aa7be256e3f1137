"""Run an emulator in its own process, the way real hardware sits outside the daemon.

An emulator sharing the driver's process also shares its GIL, so its replies can be held back by whatever the
driver's process does; a separate process keeps timing honest for demos, benchmarks and end-to-end tests.
"""

from __future__ import annotations

import select
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from drivers.errors import PortError

START_TIMEOUT_S = 15.0
"""Python start-up plus opening the pty; generous for a loaded 2-core CI machine."""
STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class FakeProcess:
    process: subprocess.Popen[str]
    path: str
    """The emulator's /dev/pts path: what a driver opens."""


@contextmanager
def fake_in_subprocess(device: str, *args: str, stderr: int | None = subprocess.DEVNULL) -> Iterator[FakeProcess]:
    """``goatd fake DEVICE ARGS…`` in a child process; yields once it has printed its pty path.

    On exit the child gets SIGTERM, then SIGKILL if it has not gone within STOP_TIMEOUT_S.
    """
    process = subprocess.Popen(
        [sys.executable, "-m", "goatd", "fake", device, *args], stdout=subprocess.PIPE, stderr=stderr, text=True
    )
    try:
        assert process.stdout is not None
        ready, _, _ = select.select([process.stdout], [], [], START_TIMEOUT_S)
        path = process.stdout.readline().strip() if ready else ""
        if not path.startswith("/dev/"):
            raise PortError(f"goatd fake {device} gave no pty path within {START_TIMEOUT_S:g} s (got {path!r})")
        yield FakeProcess(process, path)
    finally:
        process.terminate()
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=STOP_TIMEOUT_S)
