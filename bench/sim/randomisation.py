"""Domain randomisation: what the real world varies from one run to the next, drawn per run from its seed.

A run opts in with a ``randomise:`` block (in the scenario's YAML or on a mix entry): :class:`Randomise` says from
which ranges to draw, :func:`draw` makes one run's :class:`Draw` from its seed, and the dataset generator applies
it to the plant (:meth:`Draw.params`, :class:`EfficacySchedule`), the sensors (IMU mounting and bias, current
noise) and the timeline (knocks, teleoperation yaw). Without the block nothing here runs and a run is the nominal
robot, byte for byte. Only the dataset generator applies a draw: the hardware-in-the-loop bridge (``goatd sim``)
plays a randomised scenario on the nominal plant. The draws come from their own stream (a ``numpy`` Generator
seeded with the run's seed, :data:`STREAM` and the scenario's name), so a (scenario, seed) pair is reproducible,
two scenarios with one seed get different draws, and the run's noise stream is the nominal run's.

Every quantity, its default range and why (the defaults are what ``bench/mixes/randomised.yaml`` trains on):

====================  =============================  ===========================================================
quantity              default range                  why
====================  =============================  ===========================================================
wheel efficacy        each wheel weak with p 0.35    a motor that under-delivers (the paper's front-right at
                      (never both of one side),      0.75, worn gears, a low battery): any wheel, one on each side
                      efficacy 0.4-1.0 minus the     at once, so that the wheel command stops telling the motion.
                      held-out 0.45-0.65; constant,  0.45-0.65 stays out of training (a wheel at 0.5 and the
                      or healthy then changed at     live evaluation's rear-left at 0.6 are unforeseen faults), and
                      1-2 random times (p 0.5)       so do both wheels of one side weak together.
ground friction       0.5-1.2 (every contact's       lab floors from polished to rubber mat; scales the rods',
                      sliding coefficient)           the payload's and the wheels' grip together.
wheel grip            0.6-1.0 of the ground's        dusty or worn spoke tips: the wheels slip while the rods do
                                                     not, so wheel speed and motion part.
payload mass          1.4-2.0 kg                     the paper's payload is "up to 2 kg"; a lighter battery or
                                                     computer changes the sag, the inertia and every current.
IMU mounting error    0-0.25 deg about a random      what changes between runs: the payload plate's flex, the
                      axis                           sensor re-seated after maintenance. The mounting itself is
                                                     the robot's own and constant, and a lab trains on its own
                                                     robot's logs, so it is learned, not randomised: drawn per
                                                     run at 2 deg it hides the 1 deg payload tilt that is the
                                                     only static sign of a detached tendon (Table I's D vs E).
accelerometer bias    ±0.05 m/s² per axis            the MTi's turn-on bias (a few mg), drawn wider than the
                                                     nominal run's 0.02 m/s² sigma.
gyro bias             ±0.005 rad/s per axis          the MTi's turn-on bias (a few tenths of a degree per second).
motor current noise   0.004-0.02 A sigma             the XM430's current sense differs from unit to unit and with
                                                     the supply's ripple (nominal 0.008 A).
ground slope          ±5 deg with p 0.5, added to    lab floors, ramps; the payload and the rolling robot feel it.
                      the scenario's own; none on a  Pitch about the start heading (the model's only slope axis).
                      static run                     Static runs stay flat: see draw().
knocks                0-3 per minute at random       people and obstacles push the robot; 10-60 N horizontal,
                      times, 10-60 N, 0.05-0.2 s     random direction.
teleoperation yaw     ±1.0 rad/s (control's          the daemon clamps yaw commands to control.max_yaw_rad_s; the
                      max_yaw_rad_s)                 estimator must have seen the fast yaw it will be asked for.
====================  =============================  ===========================================================

Not randomised, kept for evaluation as unforeseen faults: detached tendons (the rover's and the sphere's), a stuck
winch encoder, both wheels of one side weak, and a single wheel at 0.5 or 0.6 (no efficacy is ever drawn in
:attr:`Randomise.held_out_efficacy`).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np

from bench.model.params import GoatParams
from goatd.base.layout import WHEELS
from goatd.base.schema import setting, to_dict
from goatd.control.settings import ControlSettings

STREAM = 0x52414E44
"""Second word of the draws' seed: the randomisation's stream is not the run's noise stream."""
MAX_TELEOP_YAW_RAD_S = 1.5
"""The scenario's bound on a yaw command."""
MAX_SLOPE_DEG = 30.0
"""The scenario's bound on the ground slope; a drawn slope added to the scenario's is clipped to it."""

Vec3 = tuple[float, float, float]

SIDE_PARTNER: dict[str, str] = {
    "front_left": "rear_left",
    "rear_left": "front_left",
    "rear_right": "front_right",
    "front_right": "rear_right",
}
"""The other wheel on the same side: one side's two wheels are never drawn weak together."""

_BOUNDS: dict[str, tuple[float, float]] = {
    "wheel_efficacy": (0.0, 2.0),
    "held_out_efficacy": (0.0, 2.0),
    "ground_friction": (0.05, 3.0),
    "wheel_grip": (0.05, 1.5),
    "payload_mass_kg": (0.5, 4.0),
    "imu_mount_error_deg": (0.0, 10.0),
    "current_noise_a": (0.0, 0.1),
    "slope_deg": (-15.0, 15.0),
    "knocks_per_minute": (0.0, 20.0),
    "knock_force_n": (0.0, 200.0),
    "knock_duration_s": (0.01, 1.0),
}
"""Hard limits on every range: beyond them the model is no longer a GOAT on a lab floor (or MuJoCo diverges)."""


@dataclass(frozen=True, slots=True)
class Randomise:
    """What is drawn per run and from which range; every range is ``[low, high]``, drawn uniformly."""

    wheel_efficacy: tuple[float, ...] = setting((0.4, 1.0), doc="fraction of its goal a weak wheel delivers")
    held_out_efficacy: tuple[float, ...] = setting(
        (0.45, 0.65),
        doc="efficacies never drawn: the evaluation's wheels at 0.5 and 0.6 stay unforeseen faults",
    )
    p_weak_wheel: float = setting(
        0.35,
        doc="chance each wheel is weak in a run (a wheel whose side's other wheel is already weak never is)",
        ge=0.0,
        le=1.0,
    )
    p_efficacy_change: float = setting(
        0.5,
        doc="chance a weak wheel starts healthy and changes at random times (else weak from the start)",
        ge=0.0,
        le=1.0,
    )
    max_efficacy_changes: int = setting(2, doc="most changes of a changing wheel's efficacy in a run", ge=1, le=10)
    ground_friction: tuple[float, ...] = setting((0.5, 1.2), doc="sliding friction of every contact with the floor")
    wheel_grip: tuple[float, ...] = setting((0.6, 1.0), doc="the wheels' sliding friction over the ground's")
    payload_mass_kg: tuple[float, ...] = setting((1.4, 2.0), unit="kg", doc="payload mass")
    imu_mount_error_deg: tuple[float, ...] = setting(
        (0.0, 0.25), unit="deg", doc="angle of the sensor frame's rotation on the payload, about a random axis"
    )
    accel_bias_m_s2: float = setting(0.05, unit="m/s²", doc="accelerometer bias per axis within ±this", ge=0.0, le=1.0)
    gyro_bias_rad_s: float = setting(0.005, unit="rad/s", doc="gyro bias per axis within ±this", ge=0.0, le=0.1)
    current_noise_a: tuple[float, ...] = setting((0.004, 0.02), unit="A", doc="motor current noise sigma")
    p_slope: float = setting(0.5, doc="chance the ground is tilted", ge=0.0, le=1.0)
    slope_deg: tuple[float, ...] = setting((-5.0, 5.0), unit="deg", doc="tilt added to the scenario's slope")
    knocks_per_minute: tuple[float, ...] = setting((0.0, 3.0), doc="rate of random knocks on the payload")
    knock_force_n: tuple[float, ...] = setting((10.0, 60.0), unit="N", doc="horizontal force of a knock")
    knock_duration_s: tuple[float, ...] = setting((0.05, 0.2), unit="s", doc="how long a knock lasts")
    teleop_max_yaw_rad_s: float | None = setting(
        ControlSettings().max_yaw_rad_s,
        unit="rad/s",
        doc="random teleoperation draws yaw rates from ±this (null: the scenario's own)",
        ge=0.0,
        le=MAX_TELEOP_YAW_RAD_S,
    )

    def problems(self) -> list[tuple[str, str]]:
        found = []
        for name, (lowest, highest) in _BOUNDS.items():
            value = getattr(self, name)
            if len(value) != 2:
                found.append((name, f"expected a range [low, high], found {len(value)} numbers"))
            elif value[0] > value[1]:
                found.append((name, f"expected low <= high, found {list(value)}"))
            elif value[0] < lowest or value[1] > highest:
                found.append((name, f"expected a range within [{lowest}, {highest}], found {list(value)}"))
        if not found and not _outside(self.wheel_efficacy, self.held_out_efficacy):
            found.append(("held_out_efficacy", "expected to leave part of wheel_efficacy to draw from"))
        return found


@dataclass(frozen=True, slots=True)
class EfficacyChange:
    at_s: float
    """Run time of the change."""
    wheel: str
    efficacy: float


@dataclass(frozen=True, slots=True)
class KnockDraw:
    at_s: float
    force_n: Vec3
    duration_s: float


@dataclass(frozen=True, slots=True)
class Draw:
    """One run's draws, everything a dataset records of what its run was made of."""

    efficacy: tuple[EfficacyChange, ...]
    """Every change of a wheel's efficacy, in time order; a wheel not named stays at 1."""
    ground_friction: float
    wheel_grip: float
    payload_mass_kg: float
    slope_deg: float
    """Added to the scenario's slope (0 on a flat run)."""
    imu_mount_rotvec_rad: Vec3
    """The sensor frame relative to the payload, as a rotation vector in the payload's frame."""
    accel_bias_m_s2: Vec3
    gyro_bias_rad_s: Vec3
    current_noise_a: float
    knocks: tuple[KnockDraw, ...]
    teleop_max_yaw_rad_s: float | None

    def params(self, base: GoatParams) -> GoatParams:
        """``base`` with this run's contact, mass and slope.

        MuJoCo takes a contact's sliding friction as the larger of its two geoms', so the floor is given the
        smallest of the drawn values and each body on it carries its own contact's: rods and payload the
        ground's, the wheels the ground's times their grip.
        """
        wheel = self.ground_friction * self.wheel_grip
        slope = math.degrees(base.ground_slope_rad) + self.slope_deg
        return replace(
            base,
            ground_friction=min(wheel, self.ground_friction),
            rod_ground_friction=self.ground_friction,
            payload_ground_friction=self.ground_friction,
            wheel_friction=(wheel, *base.wheel_friction[1:]),
            payload_mass_kg=self.payload_mass_kg,
            ground_slope_rad=math.radians(max(-MAX_SLOPE_DEG, min(MAX_SLOPE_DEG, slope))),
        )

    def imu_mount_quat_wxyz(self) -> tuple[float, float, float, float]:
        """The mounting error as a unit quaternion (sensor frame to payload frame)."""
        q = np.array([1.0, 0.0, 0.0, 0.0])
        mujoco.mju_quatIntegrate(q, np.asarray(self.imu_mount_rotvec_rad, dtype=float), 1.0)
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def to_dict(self) -> dict[str, Any]:
        angle = float(np.linalg.norm(self.imu_mount_rotvec_rad))
        result: dict[str, Any] = to_dict(self)
        result["imu_mount_error_deg"] = math.degrees(angle)
        return result


class EfficacySchedule:
    """Applies a draw's efficacy changes to a plant as run time passes (call :meth:`advance_to` every slice)."""

    def __init__(self, changes: tuple[EfficacyChange, ...]) -> None:
        self._changes = sorted(changes, key=lambda c: c.at_s)
        self._next = 0

    def advance_to(self, run_t_s: float, set_efficacy: Callable[[int, float], None]) -> None:
        """``set_efficacy(wheel_index, efficacy)`` for every change due at or before ``run_t_s``."""
        while self._next < len(self._changes) and self._changes[self._next].at_s <= run_t_s:
            change = self._changes[self._next]
            set_efficacy(WHEELS.index(change.wheel), change.efficacy)
            self._next += 1


def rng_for(seed: int, scenario: str) -> np.random.Generator:
    """The draws' stream of run (``scenario``, ``seed``); CRC-32 because Python's own string hash is salted."""
    return np.random.default_rng([seed, STREAM, zlib.crc32(scenario.encode())])


def draw(spec: Randomise, seed: int, duration_s: float, scenario: str, *, static: bool = False) -> Draw:
    """One run's draws from ``spec``, made from ``seed`` and the ``scenario``'s name: the same arguments, the
    same draw.

    A ``static`` run (a shape held on the spot) stands on a flat floor: tilted, the payload's own tilt, the one
    reading that tells a detached tendon from an attached one while nothing moves (Table I's D vs E, 1 deg),
    drowns in the slope's 0-5 deg, and the two shapes 0.29 m apart become the same inputs. The slope is still
    drawn, so every other draw of the run is the same either way.
    """
    rng = rng_for(seed, scenario)
    efficacy = _efficacy(spec, rng, duration_s)
    ground = _uniform(rng, spec.ground_friction)
    grip = _uniform(rng, spec.wheel_grip)
    mass = _uniform(rng, spec.payload_mass_kg)
    slope = _uniform(rng, spec.slope_deg) if rng.random() < spec.p_slope else 0.0
    if static:
        slope = 0.0
    axis = rng.normal(size=3)
    axis /= max(float(np.linalg.norm(axis)), 1e-12)
    mount = axis * math.radians(_uniform(rng, spec.imu_mount_error_deg))
    accel = rng.uniform(-spec.accel_bias_m_s2, spec.accel_bias_m_s2, 3)
    gyro = rng.uniform(-spec.gyro_bias_rad_s, spec.gyro_bias_rad_s, 3)
    current = _uniform(rng, spec.current_noise_a)
    return Draw(
        efficacy=efficacy,
        ground_friction=ground,
        wheel_grip=grip,
        payload_mass_kg=mass,
        slope_deg=slope,
        imu_mount_rotvec_rad=_vec(mount),
        accel_bias_m_s2=_vec(accel),
        gyro_bias_rad_s=_vec(gyro),
        current_noise_a=current,
        knocks=_knocks(spec, rng, duration_s),
        teleop_max_yaw_rad_s=spec.teleop_max_yaw_rad_s,
    )


def draw_efficacy(spec: Randomise, rng: np.random.Generator) -> float:
    """One efficacy from :attr:`Randomise.wheel_efficacy`, never inside :attr:`Randomise.held_out_efficacy`."""
    low, high = spec.wheel_efficacy
    band_low, band_high = spec.held_out_efficacy
    gap = max(0.0, min(high, band_high) - max(low, band_low))
    value = low + float(rng.random()) * ((high - low) - gap)
    if gap > 0.0 and value >= max(low, band_low):
        value += gap
    if band_low <= value <= band_high:
        # On an edge of the band: the nearest value outside it, on a side the range reaches.
        above = math.nextafter(band_high, math.inf)
        value = above if above <= high else math.nextafter(band_low, -math.inf)
    return value


def _efficacy(spec: Randomise, rng: np.random.Generator, duration_s: float) -> tuple[EfficacyChange, ...]:
    changes = []
    weak: set[str] = set()
    for wheel in WHEELS:
        # Both wheels of one side weak is a held-out fault; the draw is still made, so each wheel's stream stays put.
        if rng.random() >= spec.p_weak_wheel or SIDE_PARTNER[wheel] in weak:
            continue
        weak.add(wheel)
        if rng.random() < spec.p_efficacy_change:
            count = int(rng.integers(1, spec.max_efficacy_changes + 1))
            times = np.sort(rng.uniform(0.1 * duration_s, 0.9 * duration_s, count))
            changes += [EfficacyChange(float(t), wheel, draw_efficacy(spec, rng)) for t in times]
        else:
            changes.append(EfficacyChange(0.0, wheel, draw_efficacy(spec, rng)))
    return tuple(sorted(changes, key=lambda c: (c.at_s, WHEELS.index(c.wheel))))


def _knocks(spec: Randomise, rng: np.random.Generator, duration_s: float) -> tuple[KnockDraw, ...]:
    rate = _uniform(rng, spec.knocks_per_minute)
    count = int(rng.poisson(rate * duration_s / 60.0))
    knocks = []
    for t in np.sort(rng.uniform(0.0, duration_s, count)):
        heading = float(rng.uniform(-math.pi, math.pi))
        force = _uniform(rng, spec.knock_force_n)
        knocks.append(
            KnockDraw(
                float(t),
                (force * math.cos(heading), force * math.sin(heading), 0.0),
                _uniform(rng, spec.knock_duration_s),
            )
        )
    return tuple(knocks)


def _outside(span: tuple[float, ...], band: tuple[float, ...]) -> bool:
    """Whether part of the closed range ``span`` lies outside the closed range ``band``."""
    return span[0] < band[0] or span[1] > band[1]


def _uniform(rng: np.random.Generator, span: tuple[float, ...]) -> float:
    return float(rng.uniform(span[0], span[1]))


def _vec(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
