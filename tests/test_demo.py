"""``goatd demo`` (what ``make run`` runs): the simulator and the daemon in their own processes, driven over Zenoh
by a scripted operator, and a clean stop."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.timeout(120)


def test_demo_drives_the_simulated_robot_through_the_daemon_and_stops_cleanly() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "goatd", "demo", "--seconds", "12"],
        capture_output=True,
        text=True,
        timeout=100,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    out = result.stdout.replace("\r", "\n")
    assert "bring-up done" in out
    assert out.rstrip().endswith("stopped: wheels at zero, wheel torque off")
    # From 8 s the script drives the rover forward at 0.3 m/s: the daemon's wheel goals and its estimate follow.
    moving = [line for line in out.splitlines() if re.match(r"t= +(9|10|11)\.\ds cmd \+0\.30 m/s", line)]
    assert moving, out
    wheels = re.search(r"wheels m/s (\S+) (\S+) \| est (\S+) m/s", moving[-1])
    assert wheels is not None, moving[-1]
    left, right, estimate = (float(v) for v in wheels.groups())
    assert left > 0.15 and right > 0.15
    assert estimate > 0.05


def test_ctrl_c_stops_the_demo_the_daemon_and_the_simulator() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "goatd", "demo"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout is not None
        deadline = time.monotonic() + 90
        while "bring-up done" not in process.stdout.readline():
            assert time.monotonic() < deadline and process.poll() is None, "demo never finished bring-up"
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=30) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=5)
