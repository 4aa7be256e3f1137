"""``goatd probe motors`` against ``goatd fake motors``, both as real subprocesses on a pty."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator

import pytest

from drivers.fake.process import fake_in_subprocess

pytestmark = pytest.mark.timeout(30)

GOATD = [sys.executable, "-m", "goatd"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


@pytest.fixture(scope="module")
def fake_port() -> Iterator[str]:
    with fake_in_subprocess("motors") as fake:
        yield fake.path


def probe(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*GOATD, "probe", "motors", *args], capture_output=True, text=True, timeout=20, env=ENV, check=False
    )


def test_json_lists_every_motor_in_si(fake_port: str) -> None:
    result = probe("--port", fake_port, "--json")
    assert result.returncode == 0, result.stderr
    motors = [json.loads(line) for line in result.stdout.splitlines()]
    assert [m["motor_id"] for m in motors] == [11, 12, 13, 14, 21, 22]
    for motor in motors:
        assert motor["model_number"] == 1020
        assert motor["model_name"] == "XM430-W350"
        assert motor["firmware_version"] == 46
        assert motor["operating_mode"] == "position"  # factory default: nobody configured it
        assert motor["torque_enabled"] is False
        assert motor["hardware_error"] == []
        assert motor["problem"] is None
        for key in ("current_a", "velocity_rad_s", "position_rad"):
            assert isinstance(motor[key], float)


def test_listed_ids_are_pinged_one_by_one(fake_port: str) -> None:
    result = probe("--port", fake_port, "--ids", "21,11,99")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].split()[:3] == ["ID", "model", "name"]
    assert [line.split()[0] for line in lines[1:]] == ["21", "11"]
    assert "XM430-W350" in lines[1]


def test_scan_range_finds_motors_without_broadcast(fake_port: str) -> None:
    result = probe("--port", fake_port, "--json", "--scan-range", "10-13")
    assert result.returncode == 0, result.stderr
    assert [json.loads(line)["motor_id"] for line in result.stdout.splitlines()] == [11, 12, 13]


def test_no_motor_found_is_an_error(fake_port: str) -> None:
    result = probe("--port", fake_port, "--ids", "99")
    assert result.returncode == 1
    assert "no motor answered" in result.stderr


def test_missing_port_is_a_clear_error() -> None:
    result = probe("--port", "/dev/does-not-exist-goatd")
    assert result.returncode == 1
    assert result.stderr.startswith("goatd: /dev/does-not-exist-goatd: cannot open")
