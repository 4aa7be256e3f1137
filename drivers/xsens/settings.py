"""The ``imu:`` configuration section: the Xsens MTi on its serial port (SI units)."""

from __future__ import annotations

from dataclasses import dataclass

from goatd.schema import setting


@dataclass(frozen=True, slots=True)
class ImuSettings:
    port: str = setting("/dev/imu", doc="serial device of the IMU (udev symlink on the robot)")
    baudrate: int = setting(
        115200,
        unit="bit/s",
        doc="IMU baud rate; 115200 carries the 73-byte frame up to ~157 Hz",
        choices=(9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 2000000),
    )
    rate_hz: int = setting(100, unit="Hz", doc="MTData2 output rate requested at start", ge=1, le=400)
    configure: bool = setting(
        True,
        doc="send GoToConfig / SetOutputConfiguration / GoToMeasurement at start (false: use stored setup)",
    )
    ack_timeout_s: float = setting(
        0.5, unit="s", doc="how long to wait for each configuration acknowledgement", gt=0.0
    )
