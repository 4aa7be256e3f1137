"""``goatd demo`` (what ``make run`` runs): the simulator and the daemon in their own processes, driven over Zenoh
by a scripted operator, watched from a second process with the command it prints, and a clean stop."""

from __future__ import annotations

import json
import re
import shlex
import signal
import socket
import subprocess
from pathlib import Path

import pytest
from helpers import Child, wait_until

from goatd.zenoh_session import free_loopback_port

pytestmark = pytest.mark.timeout(180)
BRING_UP_TIMEOUT_S = 120.0
"""The simulator, then the daemon (its own bound is 60 s), on a loaded 2-core machine."""


def _demo(tmp_path: Path, *args: str) -> Child:
    return Child("demo", "--port", str(free_loopback_port()), "--dir", str(tmp_path), *args)


def _brought_up(demo: Child) -> None:
    wait_until(
        lambda: any("bring-up done" in line for line in demo.out) or demo.process.poll() is not None,
        BRING_UP_TIMEOUT_S,
        "the demo's bring-up",
    )
    assert demo.process.poll() is None, (demo.out, demo.err_seen)


def test_demo_drives_the_simulated_robot_through_the_daemon_and_can_be_watched(tmp_path: Path) -> None:
    with _demo(tmp_path, "--seconds", "12") as demo:
        _brought_up(demo)
        intro = "\n".join(demo.out)
        assert "Ctrl-C" in intro and "12 s" in intro
        # The command it prints for a second terminal, run as printed (plus flags that make it end and print JSON).
        watch = re.search(r"^    (.+ sub --config (\S+))$", intro, re.MULTILINE)
        assert watch is not None, intro
        assert Path(watch.group(2)) == tmp_path / "sub.yaml"
        sub = subprocess.run(
            [*shlex.split(watch.group(1)), "--json", "--seconds", "3"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        # And the bridge it prints: the demo's topics in ROS 2 terms (no ROS graph here: nobody to receive them).
        show = re.search(r"^    (.+ bridge --config (\S+))$", intro, re.MULTILINE)
        assert show is not None and Path(show.group(2)) == tmp_path / "bridge.yaml", intro
        bridge = subprocess.run(
            [*shlex.split(show.group(1)), "--seconds", "3"], capture_output=True, text=True, timeout=60, check=False
        )
        code, out, err = demo.wait(60)
    assert bridge.returncode == 0, bridge.stderr
    bridged = json.loads(bridge.stdout.splitlines()[-1])
    assert bridged["received"]["state"] >= 10 and bridged["published"]["odom"] == bridged["received"]["state"]
    assert sub.returncode == 0, sub.stderr
    states = [json.loads(line)["data"] for line in sub.stdout.splitlines() if '"topic":"state"' in line]
    assert len(states) >= 10 and all(s["schema"] == "goatd.state/1" for s in states), sub.stdout[-2000:]
    assert code == 0, err
    assert any(line.endswith("drive forward at 0.3 m/s") for line in out), out
    assert out[-1].startswith("stopped after") and out[-1].endswith("wheels at zero, wheel torque off")
    assert not any("\r" in line for line in out)  # not a terminal: one status line a second
    # From 8 s the script drives the rover forward at 0.3 m/s: the daemon's wheel goals and its estimate follow.
    moving = [line for line in out if re.match(r"t= +(9|10|11)\.\ds cmd \+0\.30 m/s", line)]
    assert moving, out
    figures = [re.search(r"wheels m/s (\S+) (\S+) \| est (\S+) m/s", line) for line in moving]
    driven = [tuple(float(v) for v in f.groups()) for f in figures if f is not None]
    assert any(left > 0.15 and right > 0.15 and estimate > 0.05 for left, right, estimate in driven), moving


def test_ctrl_c_stops_the_demo_the_daemon_and_the_simulator(tmp_path: Path) -> None:
    with _demo(tmp_path) as demo:
        _brought_up(demo)
        assert any("runs until you press Ctrl-C" in line for line in demo.out), demo.out
        demo.process.send_signal(signal.SIGINT)
        code, out, err = demo.wait(30)
    assert code == 0, err
    assert out[-1].endswith("wheels at zero, wheel torque off"), out


def test_a_busy_port_is_refused_naming_the_flag(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with Child("demo", "--port", str(port), "--dir", str(tmp_path)) as demo:
            code, out, err = demo.wait(60)
    assert code == 2
    assert f"port {port}" in err and "--port" in err
    assert not out
