"""``goatd demo`` (what ``make run`` runs): emulators in their own processes, the real drivers, a clean stop."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.timeout(60)


def test_demo_drives_the_emulated_robot_and_stops_cleanly() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "goatd", "demo", "--seconds", "4"],
        capture_output=True,
        text=True,
        timeout=45,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    out = result.stdout.replace("\r", "\n")
    assert "bring-up done" in out
    assert out.rstrip().endswith("stopped: wheels at zero, wheel torque off")
    # The script starts with the robot still, then drives forward at 0.3 m/s from t = 2 s.
    moving = [line for line in out.splitlines() if "cmd +0.30 m/s" in line]
    assert moving, out
    wheels = re.search(r"wheels m/s (\S+) (\S+) (\S+) (\S+)", moving[-1])
    assert wheels is not None
    assert all(float(v) == pytest.approx(0.3, abs=0.05) for v in wheels.groups())
    assert "IMU: no sample yet" not in moving[-1]


def test_ctrl_c_stops_the_demo_and_its_emulators() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "goatd", "demo"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout is not None
        deadline = time.monotonic() + 30
        while "bring-up done" not in process.stdout.readline():
            assert time.monotonic() < deadline and process.poll() is None, "demo never finished bring-up"
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=15) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=5)
