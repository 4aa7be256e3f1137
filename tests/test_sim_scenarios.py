"""Scenarios and mixes are data: every shipped file loads, bad files are refused with one message per problem,
and a seed fully determines a run's timeline."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.sim import scenario as scenarios
from bench.sim.mix import load_mix, run_specs
from goatd.base.errors import ConfigError

TABLE_I_ROWS = (
    "(A) Static Circle",
    "(B) Static Rover",
    "(C) Static Sphere",
    "(D) Static Intermediate w/ Tendon",
    "(E) Static Intermediate w/o Tendon",
    "Driving Forwards",
    "Yawing in Place",
    "Driving Forwards w/ dist.",
)


@pytest.mark.parametrize("name", scenarios.available())
def test_every_shipped_scenario_loads(name: str) -> None:
    loaded = scenarios.load(name)
    assert loaded.name == name
    assert all(0.0 <= e.at_s <= loaded.duration_s for e in loaded.timeline(seed=1))


def test_the_paper_rows_and_the_other_cases_are_all_there() -> None:
    loaded = [scenarios.load(n) for n in scenarios.available()]
    assert sorted(s.label for s in loaded if s.label) == sorted(TABLE_I_ROWS)
    kinds = {s.kind for s in loaded}
    assert kinds == {"static", "dynamic", "morph", "mixed"}
    assert any(s.ground_slope_deg > 0 and any(e.morph == "sphere" for e in s.events) for s in loaded)
    assert any(e.morph == "sphere" for s in loaded if s.kind == "morph" for e in s.events)
    faults = {
        field
        for s in loaded
        for e in s.events
        if e.fault is not None
        for field in ("detach_tendon", "wheel_scale", "knock", "noise_burst")
        if getattr(e.fault, field) is not None
    }
    assert faults == {"detach_tendon", "wheel_scale", "knock", "noise_burst"}


def test_teleop_timeline_is_fixed_by_its_seed_and_stays_in_range() -> None:
    teleop = scenarios.load("teleop_mixed")
    assert teleop.teleop is not None
    first, again, other = teleop.timeline(7), teleop.timeline(7), teleop.timeline(8)
    assert first == again
    assert first != other
    drives = [e.drive for e in first if e.drive is not None]
    assert len(drives) > 20
    assert all(
        abs(d.lin_m_s) <= teleop.teleop.max_lin_m_s and abs(d.yaw_rad_s) <= teleop.teleop.max_yaw_rad_s for d in drives
    )
    assert {e.morph for e in first if e.morph} <= set(teleop.teleop.shapes)
    assert [e.at_s for e in first] == sorted(e.at_s for e in first)


@pytest.mark.parametrize("seed", range(40))
def test_teleoperation_never_holds_a_detached_tendon_in_the_rover_or_the_sphere(seed: int) -> None:
    """A tendon off in the rover or the sphere is a held-out fault: teleop_mixed's operator keeps to the circle and
    the intermediate shape from before the detach (a morph takes seconds) until the tendon is back."""
    teleop = scenarios.load("teleop_mixed")
    timeline = teleop.timeline(seed)
    detach = next(e.at_s for e in timeline if e.fault is not None and e.fault.detach_tendon is not None)
    reattach = next(e.at_s for e in timeline if e.fault is not None and e.fault.reattach_tendon is not None)
    shape_at_detach = teleop.start_shape
    for event in timeline:
        if event.morph is None:
            continue
        if event.at_s <= detach:
            shape_at_detach = event.morph
        if detach - scenarios.DETACH_LEAD_S <= event.at_s <= reattach:
            assert event.morph in scenarios.DETACHED_SHAPES, f"a morph to the {event.morph} at {event.at_s} s"
    assert shape_at_detach in scenarios.DETACHED_SHAPES, f"the tendon came off in the {shape_at_detach}"


def test_bad_scenario_gets_one_message_per_problem() -> None:
    text = """
name: Bad Name
kind: racing
duration_s: 0
start_shape: blob
events:
  - {at_s: 1, drive: {lin_m_s: 3}}
  - {at_s: 2, fault: {detach_tendon: middle}}
  - {at_s: 3, fault: {knock: {force_n: [1, 2]}}}
  - {at_s: 4, morph: rover, drive: {lin_m_s: 0.1}}
"""
    with pytest.raises(ConfigError) as caught:
        scenarios.loads(text, source="bad.yaml")
    messages = "\n".join(caught.value.problems)
    for fragment in (
        "name: expected a string matching",
        "kind: expected one of static, dynamic, morph, mixed",
        "duration_s: expected > 0.0 s",
        "events[0].drive.lin_m_s: expected <= 0.5 m/s, found 3",
        "events[1].fault.detach_tendon: expected one of left, right",
        "events[2].fault.knock.force_n: expected 3 numbers",
    ):
        assert fragment in messages
    assert all(m.startswith("bad.yaml: ") for m in caught.value.problems)


def test_event_with_two_actions_and_an_unknown_shape_are_refused() -> None:
    base = "name: x\nkind: static\nduration_s: 10\n"
    with pytest.raises(ConfigError, match="exactly one of morph, tendon_m, drive, fault"):
        scenarios.loads(base + "events:\n  - {at_s: 1, morph: rover, drive: {lin_m_s: 0.1}}\n")
    with pytest.raises(ConfigError, match="expected one of circle, rover, intermediate, sphere, found 'blob'"):
        scenarios.loads(base + "start_shape: blob\n")
    with pytest.raises(ConfigError, match=r"events\[0\].at_s: expected a time within duration_s"):
        scenarios.loads(base + "events:\n  - {at_s: 11, morph: rover}\n")


def test_unknown_scenario_names_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="a_static_circle"):
        scenarios.load("no_such_scenario")


def test_default_mix_is_balanced_and_at_least_forty_minutes_with_an_unseen_test_split() -> None:
    specs = run_specs(load_mix("default"))
    train = [s for s in specs if s.split == "train"]
    test = [s for s in specs if s.split == "test"]
    static_s = sum(s.scenario.duration_s for s in train if s.scenario.kind == "static")
    moving_s = sum(s.scenario.duration_s for s in train if s.scenario.kind != "static")
    # Each robot log loses up to 6 s to the mocap take's lead and trail; 40 minutes must survive that.
    assert static_s + moving_s - 6.0 * len(train) >= 40 * 60
    assert 0.8 <= static_s / moving_s <= 1.25
    assert not {(s.scenario.name, s.seed) for s in train} & {(s.scenario.name, s.seed) for s in test}
    assert {s.scenario.label for s in test if s.scenario.label} == set(TABLE_I_ROWS)


def test_mix_reusing_a_training_run_for_testing_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "leaky.yaml"
    path.write_text(
        "name: leaky\ntrain:\n  - {scenario: a_static_circle, seeds: [1, 2]}\n"
        "test:\n  - {scenario: a_static_circle, seeds: [2]}\n"
    )
    with pytest.raises(ConfigError, match="unseen in training, found a_static_circle seed 2"):
        load_mix(path)
