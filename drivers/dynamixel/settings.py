"""The ``motors:`` configuration section: the Dynamixel bus, the four wheels and the two winches (SI units)."""

from __future__ import annotations

from dataclasses import dataclass

from goatd.base.layout import WHEELS
from goatd.base.schema import setting

# dynamixel-sdk 4.1 accepts only these rates (4.5 Mbps is refused by the SDK although the motor has it).
SDK_BAUDRATES = (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
    1000000, 1152000, 2000000, 2500000, 3000000, 3500000, 4000000,
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class WheelMotorSettings:
    id: int = setting(doc="Dynamixel ID of this wheel's motor", ge=0, le=252)
    sign: int = setting(doc="+1 or -1: turns the motor's positive direction into forward travel", choices=(-1, 1))


@dataclass(frozen=True, slots=True)
class WinchMotorSettings:
    id: int = setting(doc="Dynamixel ID of this winch's motor", ge=0, le=252)
    sign: int = setting(1, doc="+1 or -1: turns the motor's positive direction into paying tendon out", choices=(-1, 1))
    zero_position_rad: float = setting(
        0.0,
        unit="rad",
        doc=(
            "calibrated motor angle (multi-turn) at which the tendon has zero_length_m; a reboot through goatd "
            "keeps it valid, a power cycle of the motor needs a new calibration"
        ),
    )
    zero_length_m: float = setting(0.30, unit="m", doc="tendon length at the calibrated zero angle", ge=0.0)


@dataclass(frozen=True, slots=True)
class WheelsSettings:
    radius_m: float = setting(
        0.18,
        unit="m",
        doc="wheel radius; 0.4 m/s top speed needs >= 0.083 m at the motor's 46 rpm",
        gt=0.0,
        le=0.5,
    )
    velocity_limit_rad_s: float = setting(
        4.79,
        unit="rad/s",
        doc="motor Velocity Limit written at bring-up (4.79 rad/s = 200 x 0.229 rpm)",
        gt=0.0,
        le=24.5,
    )
    front_left: WheelMotorSettings = setting(WheelMotorSettings(11, -1), doc="front-left wheel motor")
    rear_left: WheelMotorSettings = setting(WheelMotorSettings(12, -1), doc="rear-left wheel motor")
    rear_right: WheelMotorSettings = setting(WheelMotorSettings(13, 1), doc="rear-right wheel motor")
    front_right: WheelMotorSettings = setting(WheelMotorSettings(14, 1), doc="front-right wheel motor")


@dataclass(frozen=True, slots=True)
class WinchesSettings:
    spool_radius_m: float = setting(0.02, unit="m", doc="radius of the winch spool the tendon winds on", gt=0.0)
    keep_torque_on_close: bool = setting(
        True, doc="keep winch torque when goatd stops (false lets the frame spring back to its rest shape)"
    )
    left: WinchMotorSettings = setting(WinchMotorSettings(21), doc="left winch motor")
    right: WinchMotorSettings = setting(WinchMotorSettings(22), doc="right winch motor")


@dataclass(frozen=True, slots=True)
class MotorsSettings:
    port: str = setting("/dev/dynamixel", doc="serial device of the Dynamixel bus (udev symlink on the robot)")
    baudrate: int = setting(
        1_000_000, unit="bit/s", doc="bus baud rate; every motor must be set to it", choices=SDK_BAUDRATES
    )
    latency_timer_s: float = setting(
        0.001,
        unit="s",
        doc="USB-serial latency timer of the adapter (udev sets 1 ms); sizes reply timeouts",
        ge=0.0,
        le=0.016,
    )
    reply_margin_s: float = setting(
        0.004,
        unit="s",
        doc="slack on every reply timeout for the host's scheduling jitter (a few ms on a Pi 5 under load)",
        ge=0.0,
        le=0.05,
    )
    retries: int = setting(
        2, doc="extra attempts of a failed read within one control tick, as far as read_budget_s allows", ge=0, le=10
    )
    read_budget_s: float = setting(
        0.03,
        unit="s",
        doc=(
            "longest a failing read of all motors may take, retries, fallback and diagnosis included (a step "
            "starts only if it fits); 30 ms allows one retry inside a 20 Hz tick; goatd run caps it at 0.8 of its "
            "control period (8 ms at 100 Hz, 4 ms at 200 Hz)"
        ),
        gt=0.0,
        le=1.0,
    )
    bus_watchdog_s: float = setting(
        0.1,
        unit="s",
        doc="motor Bus Watchdog: wheels stop if the bus is silent this long (20 ms steps)",
        ge=0.02,
        le=2.54,
    )
    allowed_model_numbers: tuple[int, ...] = setting(
        (1020,), doc="model numbers accepted at bring-up (1020 = XM430-W350); any other motor is refused"
    )
    wheels: WheelsSettings = setting(WheelsSettings, doc="the four wheel motors (velocity mode)")
    winches: WinchesSettings = setting(WinchesSettings, doc="the two winch motors (extended-position mode)")

    def problems(self) -> list[tuple[str, str]]:
        """Cross-field rules: every motor on the bus needs its own ID."""
        roles = {
            **{f"wheels.{name}.id": getattr(self.wheels, name).id for name in WHEELS},
            "winches.left.id": self.winches.left.id,
            "winches.right.id": self.winches.right.id,
        }
        seen: dict[int, str] = {}
        found = []
        for key, motor_id in roles.items():
            if motor_id in seen:
                found.append((key, f"expected an ID no other motor uses, found {motor_id} (also {seen[motor_id]})"))
            else:
                seen[motor_id] = key
        return found
