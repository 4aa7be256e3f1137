"""systemd/goatd.service: systemd-analyze verify finds nothing to warn about, and the unit says what goatd needs.

``systemd-analyze verify`` checks that ExecStart's program exists and is executable; /opt/goatd/.venv/bin/goatd
exists only on an installed robot, so the check runs on a copy of the unit (same name, every other line as is)
whose ExecStart names an executable that exists here, with the same arguments. Verify works without a running
systemd (this machine has none as PID 1). An unknown key or a bad value only warns with exit status 0, so the
test fails on any output at all, not only on the exit status.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from goatd.daemon import config

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "goatd.service"
RULES = ROOT / "systemd" / "99-goat-serial.rules"
GOATD_BIN = "/opt/goatd/.venv/bin/goatd"
EXEC_START = f"{GOATD_BIN} run --config /etc/goatd/goatd.yaml"
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(
    ANALYZE is None, reason="systemd-analyze is not installed (Debian/Ubuntu: apt-get install systemd)"
)


def parse_unit(text: str) -> dict[str, list[tuple[str, str]]]:
    """Sections of (key, value) in order; keys may repeat (DeviceAllow=, SystemCallFilter=)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current: list[tuple[str, str]] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], [])
            continue
        assert current is not None, f"key outside a section: {line}"
        key, sep, value = line.partition("=")
        assert sep, f"not a key=value line: {line}"
        current.append((key.strip(), value.strip()))
    return sections


def values(section: list[tuple[str, str]], key: str) -> list[str]:
    return [v for k, v in section if k == key]


def one(section: list[tuple[str, str]], key: str) -> str:
    found = values(section, key)
    assert len(found) == 1, f"{key}= set {len(found)} times"
    return found[0]


def seconds(value: str) -> float:
    match = re.fullmatch(r"([0-9.]+)\s*(ms|s|min)?", value)
    assert match, value
    scale = {"ms": 1e-3, "s": 1.0, "min": 60.0, None: 1.0}[match.group(2)]
    return float(match.group(1)) * scale


UNIT_SECTIONS = parse_unit(UNIT.read_text())
SERVICE = UNIT_SECTIONS["Service"]


def verifiable_copy(tmp_path: Path) -> Path:
    text = UNIT.read_text()
    assert text.count(f"ExecStart={EXEC_START}\n") == 1
    copy = tmp_path / "goatd.service"
    copy.write_text(text.replace(f"ExecStart={GOATD_BIN} ", f"ExecStart={sys.executable} "))
    return copy


@needs_analyze
def test_systemd_analyze_verify_is_silent(tmp_path: Path) -> None:
    assert ANALYZE is not None
    result = subprocess.run(
        [ANALYZE, "verify", "--man=no", str(verifiable_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    output = (result.stdout + result.stderr).strip()
    assert result.returncode == 0 and not output, output


@needs_analyze
def test_verify_would_catch_a_mistake(tmp_path: Path) -> None:
    """The check above is not vacuous: a misspelt key is reported."""
    assert ANALYZE is not None
    copy = verifiable_copy(tmp_path)
    copy.write_text(copy.read_text().replace("ProtectHome=yes", "ProtectHomes=yes"))
    result = subprocess.run(
        [ANALYZE, "verify", "--man=no", str(copy)], capture_output=True, text=True, timeout=60, check=False
    )
    assert "Unknown key" in result.stderr + result.stdout


@needs_analyze
def test_hardening_score(tmp_path: Path) -> None:
    """systemd-analyze security's overall exposure (0 best, 10 worst) stays at 2.5 or better ("OK")."""
    assert ANALYZE is not None
    result = subprocess.run(
        [ANALYZE, "security", "--offline=yes", "--threshold=25", "--no-pager", str(verifiable_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr


def test_notify_watchdog_and_restart() -> None:
    assert one(SERVICE, "Type") == "notify"
    assert one(SERVICE, "NotifyAccess") == "main"
    assert one(SERVICE, "ExecStart") == EXEC_START
    assert one(SERVICE, "Restart") == "on-failure"
    assert seconds(one(SERVICE, "RestartSec")) > 0
    # A bad config is not restarted: the status it exits with (below) is one systemd will not restart on.
    assert one(SERVICE, "RestartPreventExitStatus").split() == ["2"]
    # The loop pings at half the timeout (goatd.sdnotify); one late ping must not yet kill it.
    assert 1.0 <= seconds(one(SERVICE, "WatchdogSec")) <= 5.0
    # The daemon promises to stop within 1 s; systemd must give it at least that before SIGKILL.
    assert 1.0 <= seconds(one(SERVICE, "TimeoutStopSec")) <= 3.0


def test_user_groups_and_devices() -> None:
    assert one(SERVICE, "User") == "goatd"
    assert "dialout" in one(SERVICE, "SupplementaryGroups").split()
    # The udev rules hand the serial devices to the same group, and the config names their symlinks.
    rules = RULES.read_text()
    assert rules.count('GROUP="dialout"') == 2
    defaults = config.load(ROOT / "config" / "goatd.yaml")
    for device in (defaults.motors.port, defaults.imu.port):
        assert f'SYMLINK+="{Path(device).name}"' in rules
    assert one(SERVICE, "DevicePolicy") == "closed"
    assert set(values(SERVICE, "DeviceAllow")) == {"char-ttyUSB rw", "char-ttyACM rw"}
    assert "PrivateDevices" not in dict(SERVICE)  # it would hide /dev/ttyUSB*
    assert "modprobe@usbserial.service" in " ".join(values(UNIT_SECTIONS["Unit"], "After"))


def test_realtime_is_allowed_not_forced() -> None:
    assert int(one(SERVICE, "LimitRTPRIO")) > 0
    assert one(SERVICE, "RestrictRealtime") == "no"
    assert "CPUSchedulingPolicy" not in dict(SERVICE)


def test_hardening_keys() -> None:
    expected = {
        "ProtectSystem": "strict",
        "ProtectHome": "yes",
        "PrivateTmp": "yes",
        "NoNewPrivileges": "yes",
        "ProtectKernelTunables": "yes",
        "ProtectKernelModules": "yes",
        "ProtectControlGroups": "yes",
        "CapabilityBoundingSet": "",
        "SystemCallArchitectures": "native",
    }
    assert {key: one(SERVICE, key) for key in expected} == expected
    assert set(one(SERVICE, "RestrictAddressFamilies").split()) == {"AF_UNIX", "AF_INET", "AF_INET6", "AF_NETLINK"}
    assert "@system-service" in values(SERVICE, "SystemCallFilter")
    # Writable: only the state and log directories systemd creates for the goatd user.
    assert one(SERVICE, "StateDirectory") == "goatd"
    assert one(SERVICE, "LogsDirectory") == "goatd"
    assert values(UNIT_SECTIONS["Install"], "WantedBy") == ["multi-user.target"]


def test_install_service_target_matches_the_unit() -> None:
    makefile = (ROOT / "Makefile").read_text()
    target = makefile.split("\ninstall-service:", 1)[1].split("\n\n", 1)[0]
    assert "/opt/goatd/.venv" in target
    assert "/etc/goatd/goatd.yaml" in target
    assert "systemd/goatd.service" in target and "daemon-reload" in target and "enable goatd.service" in target
    assert "useradd --system" in target and "dialout" in target


def test_the_installed_package_carries_the_estimator_the_default_config_names() -> None:
    # The unit runs a non-editable install: a relative daemon.estimator is looked up beside the installed
    # packages, so the artefact must be package data, not only a file in the checkout.
    import fnmatch
    import tomllib

    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    named = Path(config.load(ROOT / "config" / "goatd.yaml").daemon.estimator)
    assert not named.is_absolute() and named.parts[0] == "policy"
    assert (ROOT / named).is_file()
    assert any(fnmatch.fnmatch(str(Path(*named.parts[1:])), pattern) for pattern in package_data["policy"])


def test_a_bad_config_exits_with_the_status_the_unit_does_not_restart(tmp_path: Path) -> None:
    """ExecStart's command on a config with a problem: exit status 2, the problem named, nothing started."""
    bad = tmp_path / "goatd.yaml"
    bad.write_text("robot:\n  id: goat-01\nrobot:\n  id: goat-02\n")
    argv = one(SERVICE, "ExecStart").split()[1:]  # run --config /etc/goatd/goatd.yaml
    argv[argv.index("--config") + 1] = str(bad)
    result = subprocess.run(
        [sys.executable, "-m", "goatd", *argv], capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == int(one(SERVICE, "RestartPreventExitStatus")), result.stderr
    assert "robot: key given twice, at line 1 and line 3" in result.stderr


# --- systemd/goatd-bridge.service --------------------------------------------------------------------------------

BRIDGE_UNIT = ROOT / "systemd" / "goatd-bridge.service"
BRIDGE_EXEC_START = f"{GOATD_BIN} bridge --config /etc/goatd/goatd.yaml"
BRIDGE_SECTIONS = parse_unit(BRIDGE_UNIT.read_text())
BRIDGE = BRIDGE_SECTIONS["Service"]


@needs_analyze
def test_the_bridge_unit_verifies_silently_and_scores_as_hardened(tmp_path: Path) -> None:
    assert ANALYZE is not None
    text = BRIDGE_UNIT.read_text()
    assert text.count(f"ExecStart={BRIDGE_EXEC_START}\n") == 1
    copy = tmp_path / "goatd-bridge.service"
    copy.write_text(text.replace(f"ExecStart={GOATD_BIN} ", f"ExecStart={sys.executable} "))
    verify = subprocess.run(
        [ANALYZE, "verify", "--man=no", str(copy)], capture_output=True, text=True, timeout=60, check=False
    )
    assert verify.returncode == 0 and not (verify.stdout + verify.stderr).strip(), verify.stdout + verify.stderr
    security = subprocess.run(
        [ANALYZE, "security", "--offline=yes", "--threshold=25", "--no-pager", str(copy)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert security.returncode == 0, security.stdout[-2000:] + security.stderr


def test_the_bridge_runs_after_goatd_with_its_hardening_and_below_its_priority() -> None:
    unit = BRIDGE_SECTIONS["Unit"]
    assert "goatd.service" in " ".join(values(unit, "After")) and "goatd.service" in " ".join(values(unit, "Wants"))
    assert "Requires" not in dict(unit) and "BindsTo" not in dict(unit)  # a daemon restart leaves the bridge up
    assert one(BRIDGE, "ExecStart") == BRIDGE_EXEC_START
    assert one(BRIDGE, "Type") == "notify" and one(BRIDGE, "Restart") == "on-failure"
    assert one(BRIDGE, "RestartPreventExitStatus") == "2"
    for key in ("User", "Group", "ProtectSystem", "ProtectHome", "PrivateTmp", "NoNewPrivileges",
                "ProtectKernelTunables", "ProtectKernelModules", "ProtectControlGroups", "CapabilityBoundingSet",
                "SystemCallArchitectures", "RestrictAddressFamilies", "DevicePolicy"):  # fmt: skip
        assert one(BRIDGE, key) == one(SERVICE, key), key
    assert values(BRIDGE, "SystemCallFilter") == values(SERVICE, "SystemCallFilter")
    assert not values(BRIDGE, "DeviceAllow") and one(BRIDGE, "PrivateDevices") == "yes"
    assert int(one(BRIDGE, "Nice")) > 0 and int(one(BRIDGE, "OOMScoreAdjust")) > int(one(SERVICE, "OOMScoreAdjust"))
    assert one(BRIDGE, "RestrictRealtime") == "yes"
    makefile = (ROOT / "Makefile").read_text()
    target = makefile.split("\ninstall-service:", 1)[1].split("\n\n", 1)[0]
    assert "systemd/goatd-bridge.service" in target
