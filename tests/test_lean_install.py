"""The robot installs the runtime alone: ``pip install .`` without extras brings no simulator, and runs.

What the robot gets is checked three ways: the resolved dependency set of the plain install has no MuJoCo,
matplotlib or tqdm; importing the daemon and every robot command loads none of them (nor the simulator or the
training code); and a real non-editable install of this checkout, with those packages made unimportable, brings
``goatd run`` up against emulated motors and IMU on pseudo-terminals until systemd's READY=1 and watchdog pings.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.fake.process import fake_in_subprocess, terminate
from goatd.zenoh_session import free_loopback_port

ROOT = Path(__file__).resolve().parents[1]
SIM_ONLY = ("mujoco", "matplotlib", "glfw", "OpenGL")
"""Third-party packages of the [sim] and [train] extras (and what MuJoCo drags in): never on the robot. (tqdm,
also an extra's, is left out here: torch.hub tries it on import and does without.)"""
NOT_ROBOT_CODE = (
    "bench",
    "benchmarks",
    "policy.train",
    "policy.evaluation",
    "policy.plots",
    "policy.data",
)
PIP_INSTALL = (sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--no-index")
ROBOT_MODULES = (
    "goatd.daemon.app",
    "goatd.cli",
    "goatd.commands.run",
    "goatd.commands.record",
    "goatd.commands.sub",
    "goatd.commands.keys",
    "goatd.keys",
    "goatd.commands.check_config",
    "goatd.commands.probe_motors",
    "goatd.commands.probe_imu",
    "goatd.commands.fake_motors",
    "goatd.commands.fake_imu",
    "goatd.recorder",
    "goatd.liveview",
    "drivers.dynamixel.bus",
    "drivers.xsens.mti",
    "drivers.fake.xm430",
    "drivers.fake.mti",
    "policy.export",
)

# Made unimportable in a child process, as if the extras were not installed; every attempt is written to the file
# named by GOATD_BLOCKED_LOG, so a robot code path that catches the ImportError still shows.
_BLOCKER = textwrap.dedent(
    """
    import importlib.abc, os, sys
    BLOCKED = {blocked!r}
    class _Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if any(name == b or name.startswith(b + ".") for b in BLOCKED):
                with open(os.environ["GOATD_BLOCKED_LOG"], "a") as log:
                    log.write(name + "\\n")
                raise ModuleNotFoundError(f"No module named {{name!r}} (blocked: not on the robot)", name=name)
            return None
    sys.meta_path.insert(0, _Blocker())
    """
).format(blocked=SIM_ONLY + NOT_ROBOT_CODE)


def _requirement_names(requirements: list[str]) -> set[str]:
    names = set()
    for requirement in requirements:
        name = requirement.split(";")[0]
        for stop in "<>=!~[ ":
            name = name.split(stop)[0]
        names.add(name.strip().lower())
    return names


def test_the_runtime_requirements_name_no_simulator_or_training_package() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = _requirement_names(project["dependencies"])
    assert runtime.isdisjoint(name.lower() for name in (*SIM_ONLY, "tqdm")), runtime
    assert {"dynamixel-sdk", "pyserial", "numpy", "pyyaml", "eclipse-zenoh", "torch"} <= runtime
    extras = project["optional-dependencies"]
    assert "mujoco" in _requirement_names(extras["sim"])
    assert "matplotlib" in _requirement_names(extras["train"])


def test_importing_the_daemon_and_every_robot_command_loads_no_simulator(tmp_path: Path) -> None:
    blocked_log = tmp_path / "blocked.txt"
    blocked_log.touch()
    code = _BLOCKER + textwrap.dedent(
        f"""
        import importlib, sys
        for name in {ROBOT_MODULES!r}:
            importlib.import_module(name)
        from goatd.cli import build_parser
        build_parser()
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in {SIM_ONLY!r})
        print(" ".join(loaded))
        """
    )
    env = os.environ | {"GOATD_BLOCKED_LOG": str(blocked_log)}
    done = subprocess.run(
        [sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=120, env=env, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip() == ""
    assert blocked_log.read_text() == "", "robot code tried to import: " + blocked_log.read_text()


def test_check_config_runs_with_the_simulator_absent(tmp_path: Path) -> None:
    blocked_log = tmp_path / "blocked.txt"
    blocked_log.touch()
    code = _BLOCKER + "import sys\nfrom goatd.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    env = os.environ | {"GOATD_BLOCKED_LOG": str(blocked_log)}
    done = subprocess.run(
        [sys.executable, "-c", code, "check-config", str(ROOT / "config" / "goatd.yaml")],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "goat-01" in done.stdout
    assert blocked_log.read_text() == ""


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A non-editable ``pip install`` of this checkout without its dependencies (they are this venv's), into a
    folder: the layout systemd runs from, with only the files the package ships."""
    work = tmp_path_factory.mktemp("lean")
    source = work / "src"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for package in ("goatd", "drivers", "policy", "bench"):
        shutil.copytree(ROOT / package, source / package, ignore=shutil.ignore_patterns("__pycache__"))
    target = work / "site"
    done = subprocess.run(
        [*PIP_INSTALL, "--target", str(target), str(source)],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return target


def _notify_socket(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(0.5)
    return sock


def _messages(sock: socket.socket, until: float, wanted: str, count: int) -> list[str]:
    seen: list[str] = []
    while time.monotonic() < until and sum(wanted in m for m in seen) < count:
        try:
            seen.append(sock.recv(4096).decode())
        except TimeoutError:
            continue
    return seen


@pytest.fixture
def fakes() -> Iterator[tuple[str, str]]:
    with fake_in_subprocess("motors") as motors, fake_in_subprocess("imu", "--rate", "100") as imu:
        yield motors.path, imu.path


def test_goatd_run_from_a_plain_install_ticks_with_the_simulator_absent(
    installed: Path, fakes: tuple[str, str], tmp_path: Path
) -> None:
    motor_port, imu_port = fakes
    config = tmp_path / "goatd.yaml"
    port = free_loopback_port()
    config.write_text(
        "robot: {id: lean}\n"
        f"zenoh: {{mode: peer, listen: ['tcp/127.0.0.1:{port}'], connect: [], multicast_scouting: false}}\n"
        "daemon: {realtime_priority: 0}\n"
    )
    blocked_log = tmp_path / "blocked.txt"
    blocked_log.touch()
    sock = _notify_socket(tmp_path / "notify")
    code = _BLOCKER + textwrap.dedent(
        """
        import sys
        import goatd
        assert goatd.__file__.startswith(sys.argv[1]), goatd.__file__
        from goatd.cli import main
        sys.exit(main(sys.argv[2:]))
        """
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "GOATD_CONFIG")}
    env |= {
        "PYTHONPATH": str(installed),
        "GOATD_BLOCKED_LOG": str(blocked_log),
        "NOTIFY_SOCKET": str(sock.getsockname()),
        "WATCHDOG_USEC": "1000000",  # pings every half second, as under the unit's WatchdogSec
    }
    argv = ["run", "--config", str(config), "--motor-port", motor_port, "--imu-port", imu_port]
    # The daemon runs from a folder that is not the checkout, as under systemd.
    daemon = subprocess.Popen(
        [sys.executable, "-c", code, str(installed), *argv], env=env, cwd=tmp_path, stderr=subprocess.PIPE
    )
    try:
        seen = _messages(sock, time.monotonic() + 60.0, "WATCHDOG=1", 3)
        assert daemon.poll() is None, daemon.stderr.read().decode()[-3000:] if daemon.stderr else ""
        assert any("READY=1" in m for m in seen), seen
        assert sum("WATCHDOG=1" in m for m in seen) >= 3, seen
    finally:
        status = terminate(daemon, timeout_s=10.0)
        stderr = daemon.stderr.read().decode() if daemon.stderr else ""
        sock.close()
    assert status == 0, stderr[-3000:]
    assert blocked_log.read_text() == "", "robot code tried to import: " + blocked_log.read_text()
