"""Scenarios as data: what the simulated robot is asked to do, and what goes wrong, on a timeline.

A scenario is one YAML file in ``bench/scenarios/`` (see its README for every key). It is validated by the same
loader as the daemon's config (:func:`goatd.daemon.config.section`), so a bad file gets one message per problem naming
the key. A scenario says:

* where the run starts: ground slope and a settled start shape (a named shape or two tendon lengths);
* a timeline of events, each at ``at_s``: a morph (named shape or tendon lengths), a drive command (forward speed
  and yaw rate, held until the next one), or a fault (detach or reattach a tendon, a stuck winch encoder, scale
  a wheel's velocity, knock the payload, a sensor-noise burst);
* optionally a random teleoperation block that mixes drives and morphs, drawn from the run's seed, so the same
  scenario file with another seed is another run;
* optionally a ``randomise:`` block: the plant, the sensors and random knocks drawn per run from the seed
  (:mod:`bench.sim.randomisation`); a mix can also put one on any scenario (:meth:`Scenario.randomised`).

The dataset generator plays the whole timeline itself; the hardware-in-the-loop bridge plays the plant's part
(start, slope, faults) and publishes the commands for the daemon to obey.
"""

from __future__ import annotations

import random
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bench.model.shapes import SHAPES
from bench.sim.randomisation import Draw, Randomise
from goatd.base.errors import ConfigError
from goatd.base.layout import WHEELS, WINCHES
from goatd.base.schema import exactly_one_field, parse_yaml, section, setting, to_dict

SHAPE_NAMES: tuple[str, ...] = tuple(SHAPES)
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
NAME_PATTERN = r"[a-z0-9][a-z0-9_]{0,63}"
MAX_LIN_M_S = 0.5
MAX_YAW_RAD_S = 1.5


@dataclass(frozen=True, slots=True)
class Drive:
    lin_m_s: float = setting(0.0, unit="m/s", doc="forward speed command", ge=-MAX_LIN_M_S, le=MAX_LIN_M_S)
    yaw_rad_s: float = setting(
        0.0, unit="rad/s", doc="yaw rate command, left positive", ge=-MAX_YAW_RAD_S, le=MAX_YAW_RAD_S
    )


@dataclass(frozen=True, slots=True)
class WheelScale:
    wheel: str = setting(doc="which wheel", choices=WHEELS)
    factor: float = setting(doc="multiplies every velocity goal of that wheel (1 restores it)", ge=0.0, le=2.0)


@dataclass(frozen=True, slots=True)
class Knock:
    force_n: tuple[float, ...] = setting(doc="force on the payload, world frame [x, y, z]", unit="N")
    duration_s: float = setting(0.1, unit="s", doc="how long the force lasts", gt=0.0, le=5.0)

    def problems(self) -> list[tuple[str, str]]:
        if len(self.force_n) != 3:
            return [("force_n", f"expected 3 numbers [x, y, z], found {len(self.force_n)}")]
        if max(abs(f) for f in self.force_n) > 500.0:
            return [("force_n", f"expected forces within ±500 N, found {list(self.force_n)}")]
        return []


@dataclass(frozen=True, slots=True)
class NoiseBurst:
    scale: float = setting(doc="sensor noise multiplied by this", ge=1.0, le=1000.0)
    duration_s: float = setting(unit="s", doc="how long the burst lasts", gt=0.0, le=60.0)


@dataclass(frozen=True, slots=True)
class Fault:
    detach_tendon: str | None = setting(None, doc="this winch's tendon comes off the frame", choices=WINCHES)
    reattach_tendon: str | None = setting(None, doc="this winch's tendon is put back", choices=WINCHES)
    stuck_encoder: str | None = setting(
        None, doc="this winch's encoder keeps its present reading while the winch turns on", choices=WINCHES
    )
    wheel_scale: WheelScale | None = setting(None, doc="a wheel that under- or over-delivers")
    knock: Knock | None = setting(None, doc="a push on the payload")
    noise_burst: NoiseBurst | None = setting(None, doc="all sensors noisier for a while")

    def problems(self) -> list[tuple[str, str]]:
        return exactly_one_field(self, "(fault)")


@dataclass(frozen=True, slots=True)
class Event:
    at_s: float = setting(unit="s", doc="when, from the start of the run", ge=0.0)
    morph: str | None = setting(None, doc="reel the winches to this named shape")
    tendon_m: tuple[float, ...] = setting((), unit="m", doc="reel the winches to these lengths [left, right]")
    drive: Drive | None = setting(None, doc="forward speed and yaw rate, held until the next drive")
    fault: Fault | None = setting(None, doc="something goes wrong (or is put right)")

    def problems(self) -> list[tuple[str, str]]:
        given = [n for n in ("morph", "tendon_m", "drive", "fault") if getattr(self, n) not in (None, ())]
        found = []
        if len(given) != 1:
            found.append(("(event)", f"expected exactly one of morph, tendon_m, drive, fault; found {given or 'none'}"))
        if self.morph is not None and self.morph not in SHAPE_NAMES:
            found.append(("morph", f"expected one of {', '.join(SHAPE_NAMES)}, found {self.morph!r}"))
        if self.tendon_m and len(self.tendon_m) != 2:
            found.append(("tendon_m", f"expected 2 lengths [left, right], found {len(self.tendon_m)}"))
        return found


@dataclass(frozen=True, slots=True)
class Teleop:
    """Random teleoperation: segments of held commands, each a drive, a stop or a morph."""

    from_s: float = setting(0.0, unit="s", doc="when the random segments start", ge=0.0)
    segment_min_s: float = setting(2.0, unit="s", doc="shortest segment", gt=0.0)
    segment_max_s: float = setting(8.0, unit="s", doc="longest segment", gt=0.0)
    max_lin_m_s: float = setting(0.4, unit="m/s", doc="forward speeds are drawn from ±this", ge=0.0, le=MAX_LIN_M_S)
    max_yaw_rad_s: float = setting(1.0, unit="rad/s", doc="yaw rates are drawn from ±this", ge=0.0, le=MAX_YAW_RAD_S)
    shapes: tuple[str, ...] = setting(("circle", "rover"), doc="named shapes a morph segment picks from")
    p_still: float = setting(0.3, doc="chance a segment stands still", ge=0.0, le=1.0)
    p_morph: float = setting(0.2, doc="chance a segment morphs (and stands still while it does)", ge=0.0, le=1.0)

    def problems(self) -> list[tuple[str, str]]:
        found = []
        if self.segment_max_s < self.segment_min_s:
            found.append(
                ("segment_max_s", f"expected >= segment_min_s {self.segment_min_s}, found {self.segment_max_s}")
            )
        if self.p_still + self.p_morph > 1.0:
            found.append(("p_morph", f"expected p_still + p_morph <= 1, found {self.p_still + self.p_morph}"))
        for shape in self.shapes:
            if shape not in SHAPE_NAMES:
                found.append(("shapes", f"expected names from {', '.join(SHAPE_NAMES)}, found {shape!r}"))
        return found


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str = setting(doc="identifier: lower case, digits, '_'", pattern=NAME_PATTERN)
    kind: str = setting(
        doc="static (held shape, no drive), dynamic (driving), morph or mixed",
        choices=("static", "dynamic", "morph", "mixed"),
    )
    duration_s: float = setting(unit="s", doc="length of the run", gt=0.0, le=3600.0)
    description: str = setting("", doc="what the scenario shows")
    label: str = setting("", doc="the row it reproduces in the paper's Table I, if any")
    ground_slope_deg: float = setting(0.0, unit="deg", doc="ground pitch, +x downhill", ge=-30.0, le=30.0)
    start_shape: str = setting("circle", doc="named shape the run starts settled in")
    start_tendon_m: tuple[float, ...] = setting((), unit="m", doc="or: tendon lengths [left, right] to start in")
    events: tuple[Event, ...] = setting((), doc="the timeline")
    teleop: Teleop | None = setting(None, doc="random teleoperation after the timeline's start")
    closed_loop: bool = setting(
        False,
        doc=(
            "the dataset generator drives through the daemon's PID and wheel limits on the true velocities, as the "
            "robot under goatd run is driven (false: the open-loop mix of the command)"
        ),
    )
    randomise: Randomise | None = setting(
        None,
        doc=(
            "per-run randomisation of the plant, the sensors and knocks, drawn from the seed (absent: the nominal "
            "robot); see bench/sim/randomisation.py for every range and its reason"
        ),
    )

    def problems(self) -> list[tuple[str, str]]:
        found = []
        if self.start_shape not in SHAPE_NAMES:
            found.append(("start_shape", f"expected one of {', '.join(SHAPE_NAMES)}, found {self.start_shape!r}"))
        if self.start_tendon_m and len(self.start_tendon_m) != 2:
            found.append(("start_tendon_m", f"expected 2 lengths [left, right], found {len(self.start_tendon_m)}"))
        for i, event in enumerate(self.events):
            if event.at_s > self.duration_s:
                found.append(
                    (f"events[{i}].at_s", f"expected a time within duration_s {self.duration_s}, found {event.at_s}")
                )
        return found

    def timeline(self, seed: int, randomised: Draw | None = None) -> list[Event]:
        """Every event of the run in time order, random teleoperation drawn from ``seed`` included; with
        ``randomised``, its knocks too, and the teleoperation's yaw rates drawn from its range."""
        events = list(self.events)
        teleop = self.teleop
        if teleop is not None and randomised is not None and randomised.teleop_max_yaw_rad_s is not None:
            teleop = replace(teleop, max_yaw_rad_s=randomised.teleop_max_yaw_rad_s)
        if teleop is not None:
            events += _teleop_events(
                teleop,
                self.duration_s,
                random.Random(seed),
                _detached_spans(self.events, self.duration_s),
                self.start_shape,
            )
        if randomised is not None:
            events += [
                Event(at_s=k.at_s, fault=Fault(knock=Knock(force_n=k.force_n, duration_s=k.duration_s)))
                for k in randomised.knocks
            ]
        return sorted(events, key=lambda e: e.at_s)

    def randomised(self, randomise: Randomise) -> Scenario:
        """This scenario under ``randomise``, as another scenario: ``<name>_randomised``, with no Table I label
        (its runs are not the paper's conditions, so they must not join a Table I row)."""
        return replace(self, name=f"{self.name}_randomised", label="", randomise=randomise)


DETACHED_SHAPES: tuple[str, ...] = ("circle", "intermediate")
"""The shapes random teleoperation keeps to while a tendon is off: a tendon detached in the rover or the sphere is
one of the evaluation's unforeseen faults, so no training run may show it."""
DETACH_LEAD_S = 5.0
"""How long before a scheduled detach the teleoperation already keeps to :data:`DETACHED_SHAPES` (a morph takes a
few seconds to finish)."""


def _detached_spans(events: tuple[Event, ...], duration_s: float) -> list[tuple[float, float]]:
    """(from, to) run times during which some tendon is off, from :data:`DETACH_LEAD_S` before it comes off."""
    spans: list[tuple[float, float]] = []
    off: dict[str, float] = {}
    for e in sorted(events, key=lambda e: e.at_s):
        if e.fault is not None and e.fault.detach_tendon is not None:
            off.setdefault(e.fault.detach_tendon, e.at_s)
        elif e.fault is not None and e.fault.reattach_tendon in off:
            spans.append((off.pop(e.fault.reattach_tendon) - DETACH_LEAD_S, e.at_s))
    spans += [(at - DETACH_LEAD_S, duration_s) for at in off.values()]
    return spans


def _teleop_events(
    t: Teleop, duration_s: float, rng: random.Random, detached: list[tuple[float, float]], start_shape: str
) -> list[Event]:
    events = []
    now = t.from_s
    shape = start_shape  # tracked only to leave the rover and the sphere before a tendon comes off
    safe = [s for s in t.shapes if s in DETACHED_SHAPES] or [DETACHED_SHAPES[0]]
    while now < duration_s:
        roll = rng.random()
        # A segment overlapping a detached span may not end in (or stay in) the rover or the sphere.
        guarded = any(now <= hi and now + t.segment_max_s >= lo for lo, hi in detached)
        if guarded and shape not in DETACHED_SHAPES:
            events.append(Event(at_s=now, drive=Drive()))
            shape = rng.choice(safe)
            events.append(Event(at_s=now, morph=shape))
        elif roll < t.p_morph:
            events.append(Event(at_s=now, drive=Drive()))
            shape = rng.choice(safe if guarded else t.shapes)
            events.append(Event(at_s=now, morph=shape))
        elif roll < t.p_morph + t.p_still:
            events.append(Event(at_s=now, drive=Drive()))
        else:
            lin = rng.uniform(-t.max_lin_m_s, t.max_lin_m_s)
            yaw = rng.uniform(-t.max_yaw_rad_s, t.max_yaw_rad_s)
            # Half the driving segments are pure: straight or turning on the spot, as in the paper's runs.
            style = rng.random()
            if style < 0.25:
                yaw = 0.0
            elif style < 0.5:
                lin = 0.0
            events.append(Event(at_s=now, drive=Drive(lin, yaw)))
        now += rng.uniform(t.segment_min_s, t.segment_max_s)
    return events


def loads(text: str, *, source: str = "<string>") -> Scenario:
    data = parse_yaml(text, source=source)
    return section(Scenario, {} if data is None else data, source=source)


def load(name_or_path: str | Path) -> Scenario:
    """A scenario by file path, or by name from ``bench/scenarios/``."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        known = ", ".join(available())
        raise ConfigError(str(path), [f"{path}: cannot read scenario: {exc.strerror or exc} (known: {known})"]) from exc
    return loads(text, source=str(path))


def available() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def as_dict(scenario: Scenario) -> Mapping[str, Any]:
    result: Mapping[str, Any] = to_dict(scenario)
    return result
