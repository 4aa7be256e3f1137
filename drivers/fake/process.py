"""Run an emulator in its own process, the way real hardware sits outside the daemon.

An emulator sharing the driver's process also shares its GIL, so its replies can be held back by whatever the
driver's process does; a separate process keeps timing honest for demos, benchmarks and end-to-end tests.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from drivers.errors import PortError

START_TIMEOUT_S = 15.0
"""Python start-up plus opening the pty; generous for a loaded 2-core CI machine."""
STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class FakeProcess:
    process: subprocess.Popen[bytes]
    path: str
    """The emulator's /dev/pts path: what a driver opens."""


@contextmanager
def fake_in_subprocess(device: str, *args: str, stderr: int | None = subprocess.DEVNULL) -> Iterator[FakeProcess]:
    """``goatd fake DEVICE ARGS…`` in a child process; yields once it has printed its pty path."""
    with goatd_child(["fake", device, *args], 1, stderr=stderr) as (process, lines):
        if not lines[0].startswith("/dev/"):
            raise PortError(f"goatd fake {device} gave no pty path within {START_TIMEOUT_S:g} s (got {lines[0]!r})")
        yield FakeProcess(process, lines[0])


@contextmanager
def goatd_child(
    args: Sequence[str], lines: int, *, stderr: int | None = subprocess.DEVNULL, timeout_s: float = START_TIMEOUT_S
) -> Iterator[tuple[subprocess.Popen[bytes], list[str]]]:
    """``goatd ARGS…`` in a child process; yields it with the first ``lines`` lines of its stdout (fewer, padded
    with "", if it printed less within ``timeout_s``).

    On exit the child gets SIGTERM, then SIGKILL if it has not gone within STOP_TIMEOUT_S. Its stdout is read
    unbuffered, so nothing it printed after those lines is held in this process.
    """
    process = subprocess.Popen([sys.executable, "-m", "goatd", *args], stdout=subprocess.PIPE, stderr=stderr)
    try:
        assert process.stdout is not None
        got = _read_lines(process.stdout.fileno(), lines, timeout_s)
        yield process, got + [""] * (lines - len(got))
    finally:
        terminate(process)


def terminate(process: subprocess.Popen[bytes], timeout_s: float = STOP_TIMEOUT_S) -> int:
    """SIGTERM, then SIGKILL if the child has not gone within ``timeout_s``; its exit status."""
    process.terminate()
    try:
        return process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait(timeout=timeout_s)


def _read_lines(fd: int, count: int, timeout_s: float) -> list[str]:
    deadline = time.monotonic() + timeout_s
    buffer = b""
    while buffer.count(b"\n") < count:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            break
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        buffer += chunk
    return [line.decode(errors="replace").strip() for line in buffer.split(b"\n")[:count] if line]
