"""The daemon's configuration file (``config/goatd.yaml``): its sections, and loading it.

The sections are declared next to their consumers with :func:`goatd.base.schema.setting`; loading walks those
declarations (:func:`goatd.base.schema.section`), so loading a config imports neither torch nor zenoh.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from drivers.dynamixel.settings import MotorsSettings
from drivers.xsens.settings import ImuSettings
from goatd.base import schema
from goatd.base.errors import ConfigError
from goatd.base.schema import setting
from goatd.control.settings import ControlSettings
from goatd.daemon import DaemonSettings
from goatd.ros.settings import BridgeSettings
from goatd.zenoh_session import ZenohSettings

ROBOT_ID_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}"


@dataclass(frozen=True, slots=True)
class RobotSettings:
    id: str = setting(
        doc="robot name; the Zenoh key prefix goat/<id>/ (letters, digits, '-' and '_')",
        pattern=ROBOT_ID_PATTERN,
    )


@dataclass(frozen=True, slots=True)
class Config:
    """The whole resolved configuration."""

    robot: RobotSettings = setting(doc="identity of this robot")
    motors: MotorsSettings = setting(MotorsSettings, doc="the Dynamixel bus: wheels and winches")
    imu: ImuSettings = setting(ImuSettings, doc="the payload IMU")
    zenoh: ZenohSettings = setting(ZenohSettings, doc="the Zenoh session: telemetry out, commands in")
    control: ControlSettings = setting(ControlSettings, doc="the control loop: PID, width, limits, safety, shapes")
    daemon: DaemonSettings = setting(DaemonSettings, doc="goatd run: the estimator artefact, fault recovery")
    bridge: BridgeSettings = setting(BridgeSettings, doc="goatd bridge: the ROS 2 graph (rmw_zenoh) and Foxglove")


def load(path: str | Path) -> Config:
    """Read and validate a configuration file; raise ConfigError listing every problem."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(source, [f"{source}: cannot read: {exc.strerror or exc}"]) from exc
    return loads(text, source=source)


def loads(text: str, *, source: str = "<string>") -> Config:
    """Validate YAML text (``source`` names it in messages)."""
    data = schema.parse_yaml(text, source=source)
    return schema.section(Config, {} if data is None else data, source=source)


def describe() -> Iterator[tuple[str, str, str, str]]:
    """Every key of the file as (path, type, unit, meaning): what the default file's comments are checked against."""
    return schema.describe(Config)
