"""``goatd sim`` as a child process, the way the robot's hardware sits outside the daemon's process."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from drivers.errors import PortError

START_TIMEOUT_S = 30.0
"""Python, MuJoCo and the model compile, on a loaded 2-core machine."""
STOP_TIMEOUT_S = 10.0


@dataclass(frozen=True, slots=True)
class SimProcess:
    process: subprocess.Popen[bytes]
    motor_port: str
    imu_port: str


@contextmanager
def sim_in_subprocess(*args: str) -> Iterator[SimProcess]:
    """``goatd sim ARGS…`` in a child; yields once it has printed both pty paths. SIGTERM (then SIGKILL) on exit.

    The child's stdout is read unbuffered, line by line, so nothing it prints later waits in this process.
    """
    process = subprocess.Popen(
        [sys.executable, "-m", "goatd", "sim", *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
    )
    try:
        assert process.stdout is not None
        lines = _lines(process.stdout.fileno(), 2, START_TIMEOUT_S)
        if len(lines) < 2 or not lines[0].startswith("motors: /dev/") or not lines[1].startswith("imu: /dev/"):
            raise PortError(f"goatd sim gave no pty paths within {START_TIMEOUT_S:g} s (got {lines!r})")
        yield SimProcess(process, lines[0].split()[-1], lines[1].split()[-1])
    finally:
        process.terminate()
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=STOP_TIMEOUT_S)


def _lines(fd: int, count: int, timeout_s: float) -> list[str]:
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
    return [line.decode(errors="replace") for line in buffer.split(b"\n")[:count]]
