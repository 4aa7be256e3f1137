"""``goatd fake imu`` and ``goatd probe imu`` as separate processes, the way a person uses them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.fake.process import fake_in_subprocess
from drivers.fake.pty import PtyPort

ROOT = Path(__file__).resolve().parents[1]
GOATD = [sys.executable, "-m", "goatd"]


@pytest.fixture
def fake_imu() -> Iterator[tuple[subprocess.Popen[str], str]]:
    with fake_in_subprocess("imu", "--rate", "50") as fake:
        yield fake.process, fake.path


def test_fake_and_probe_processes(fake_imu: tuple[subprocess.Popen[str], str]) -> None:
    proc, path = fake_imu
    assert path.startswith("/dev/")
    probe = subprocess.run(
        [*GOATD, "probe", "imu", "--port", path, "--seconds", "1", "--json"],
        check=False,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert probe.returncode == 0, probe.stderr
    lines = probe.stdout.strip().splitlines()
    report = json.loads(lines[-1])
    assert report["connected"] is True
    assert report["frames"] > 0 and report["rate_hz"] > 0
    assert report["bad_checksums"] == 0
    assert report["sample"]["gravity_direction"] == pytest.approx([0.0, 0.0, -1.0], abs=1e-6)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=5) == 0


def test_sigint_also_stops_the_fake_cleanly(fake_imu: tuple[subprocess.Popen[str], str]) -> None:
    proc, path = fake_imu
    assert os.path.exists(path)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=5) == 0


def test_probe_of_a_silent_port_fails_clearly() -> None:
    port = PtyPort()
    try:
        probe = subprocess.run(
            [*GOATD, "probe", "imu", "--port", port.path, "--seconds", "1"],
            check=False,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=20,
        )
    finally:
        port.close()
    assert probe.returncode != 0
    assert "did not answer GoToConfig" in probe.stderr
    assert port.path in probe.stderr
