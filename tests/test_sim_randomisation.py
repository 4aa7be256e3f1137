"""Per-run randomisation: draws inside their documented ranges and reproducible from the seed, held-out faults
never drawn, draws that really change the plant and the sensors, nominal scenarios untouched, bad blocks refused."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.model.build import load_model
from bench.model.params import DEFAULT
from bench.sim import scenario as scenarios
from bench.sim.dataset import RunSpec, generate_run
from bench.sim.mix import load_mix, run_specs
from bench.sim.randomisation import Draw, EfficacyChange, Randomise, draw, draw_efficacy, rng_for
from bench.sim.robot import SimRobot
from bench.sim.sensors import mounted
from drivers.dynamixel.settings import MotorsSettings
from drivers.fake.mti import ImuTruth
from goatd.base.errors import ConfigError
from goatd.base.formats.robot_log import read_robot_log
from goatd.base.formats.sensors import sensors_arrays
from goatd.base.layout import WHEELS
from goatd.control.mixing import to_wheels

pytestmark = pytest.mark.timeout(120)

SPEC = Randomise()
LEFT = ("front_left", "rear_left")
RIGHT = ("rear_right", "front_right")


def _within(value: float, span: tuple[float, ...]) -> bool:
    return span[0] <= value <= span[1]


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), duration_s=st.floats(5.0, 600.0))
def test_every_draw_lies_in_its_documented_range(seed: int, duration_s: float) -> None:
    d = draw(SPEC, seed, duration_s, "teleop_mixed_randomised")
    for change in d.efficacy:
        assert change.wheel in WHEELS
        assert 0.0 <= change.at_s <= duration_s
        assert _within(change.efficacy, SPEC.wheel_efficacy)
        assert not _within(change.efficacy, SPEC.held_out_efficacy), "a held-out efficacy was drawn"
    assert _within(d.ground_friction, SPEC.ground_friction)
    assert _within(d.wheel_grip, SPEC.wheel_grip)
    assert _within(d.payload_mass_kg, SPEC.payload_mass_kg)
    assert d.slope_deg == 0.0 or _within(d.slope_deg, SPEC.slope_deg)
    assert _within(math.degrees(float(np.linalg.norm(d.imu_mount_rotvec_rad))), SPEC.imu_mount_error_deg)
    assert max(abs(b) for b in d.accel_bias_m_s2) <= SPEC.accel_bias_m_s2
    assert max(abs(b) for b in d.gyro_bias_rad_s) <= SPEC.gyro_bias_rad_s
    assert _within(d.current_noise_a, SPEC.current_noise_a)
    for knock in d.knocks:
        assert 0.0 <= knock.at_s <= duration_s
        assert knock.force_n[2] == 0.0
        assert _within(math.hypot(knock.force_n[0], knock.force_n[1]), (9.999, 60.001))
        assert _within(knock.duration_s, SPEC.knock_duration_s)
    assert d.teleop_max_yaw_rad_s == 1.0
    params = d.params(DEFAULT)
    assert params.ground_friction <= min(params.rod_ground_friction, params.wheel_friction[0])


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_a_seed_gives_one_draw_and_other_seeds_other_draws(seed: int) -> None:
    one = draw(SPEC, seed, 120.0, "a_static_circle_randomised")
    assert one == draw(SPEC, seed, 120.0, "a_static_circle_randomised")
    assert one != draw(SPEC, seed + 1, 120.0, "a_static_circle_randomised")
    assert one != draw(SPEC, seed, 120.0, "b_static_rover_randomised"), "two scenarios, one seed, one draw"


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_a_static_run_stands_flat_and_keeps_every_other_draw(seed: int) -> None:
    moving = draw(SPEC, seed, 60.0, "d_static_intermediate_randomised")
    still = draw(SPEC, seed, 60.0, "d_static_intermediate_randomised", static=True)
    assert still.slope_deg == 0.0
    assert dataclasses.replace(moving, slope_deg=0.0) == still


def test_draws_cover_the_cases_the_real_world_has() -> None:
    """Over many seeds: weak wheels constant and changing, several at once (one per side), every wheel, both
    ends of the efficacy range, slopes both ways and flat, runs with and without knocks; never a weak side."""
    draws = [draw(SPEC, seed, 300.0, "teleop_mixed_randomised") for seed in range(400)]
    weak = [{c.wheel for c in d.efficacy} for d in draws]
    assert set().union(*weak) == set(WHEELS)
    assert any(len(w) >= 2 for w in weak)
    assert not any(set(LEFT) <= w or set(RIGHT) <= w for w in weak), "both wheels of one side weak is held out"
    assert any(c.at_s == 0.0 for d in draws for c in d.efficacy)
    assert any(c.at_s > 0.0 for d in draws for c in d.efficacy)
    efficacies = [c.efficacy for d in draws for c in d.efficacy]
    assert min(efficacies) < 0.45 and max(efficacies) > 0.95
    assert any(d.slope_deg < -1.0 for d in draws) and any(d.slope_deg > 1.0 for d in draws)
    assert any(d.slope_deg == 0.0 for d in draws)
    assert any(d.knocks for d in draws) and any(not d.knocks for d in draws)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), low=st.floats(0.0, 0.9), band=st.floats(0.0, 0.3))
def test_an_efficacy_is_never_drawn_in_the_held_out_band(seed: int, low: float, band: float) -> None:
    spec = Randomise(wheel_efficacy=(low, 1.0), held_out_efficacy=(0.5 - band / 2, 0.5 + band / 2))
    if not spec.problems():
        value = draw_efficacy(spec, rng_for(seed, "x"))
        assert low <= value <= 1.0
        assert not (spec.held_out_efficacy[0] <= value <= spec.held_out_efficacy[1])


def test_a_weak_wheel_delivers_its_efficacy_of_the_goal() -> None:
    """The plant: a wheel at 0.6 turns at 0.6 of its goal while the others track theirs."""
    robot = SimRobot()
    weak = WHEELS.index("rear_left")
    robot.set_wheel_efficacy(weak, 0.6)
    goals = [rim / DEFAULT.wheel_radius_m for rim in to_wheels(-0.15, 0.15)]
    for k, goal in enumerate(goals):
        robot.set_wheel(k, goal)
    for _ in range(100):
        robot.advance(0.01)
    speeds = robot.readings().wheel_velocity_rad_s
    ratios = [speed / goal for speed, goal in zip(speeds, goals, strict=True)]
    assert ratios[weak] == pytest.approx(0.6, abs=0.05)
    assert all(r == pytest.approx(1.0, abs=0.08) for k, r in enumerate(ratios) if k != weak)


def test_a_randomised_run_logs_the_weak_wheel_and_records_every_draw(tmp_path: Path) -> None:
    """Through the dataset generator: the drawn weak wheel's logged rim speed is its efficacy of its commanded
    rim speed, and truth.json and the run's result say what the run was made of."""
    scenario = dataclasses.replace(scenarios.load("g_yawing_in_place"), duration_s=8.0).randomised(SPEC)

    def expected_draw(seed: int) -> Draw:
        return draw(SPEC, seed, scenario.duration_s, scenario.name)

    seed = next(
        s
        for s in range(1000)
        if len((d := expected_draw(s)).efficacy) == 1
        and d.efficacy[0].at_s == 0.0
        and d.efficacy[0].efficacy < 0.8
        and not d.knocks
    )
    expected = expected_draw(seed)
    change: EfficacyChange = expected.efficacy[0]
    result = generate_run(RunSpec(scenario, seed, "train"), tmp_path, motors=MotorsSettings())
    assert result.name == f"g_yawing_in_place_randomised__s{seed}" and result.label == ""
    truth = json.loads((tmp_path / result.truth).read_text())
    assert truth["randomisation"] == json.loads(json.dumps(expected.to_dict()))
    assert result.randomisation == expected.to_dict()
    arrays = sensors_arrays(read_robot_log(tmp_path / result.robot_log).records("sensors"))
    command = np.asarray(arrays["wheels.command_m_s"])
    velocity = np.asarray(arrays["wheels.velocity_m_s"])
    turning = np.abs(command[:, 0]) > 0.05
    assert turning.sum() > 20
    k = WHEELS.index(change.wheel)
    # The log's command is the one in effect when the tick starts; the wheel follows it within ~0.1 s.
    steady = turning & np.roll(turning, 4)
    ratios = [
        float(np.median(velocity[steady, j] / command[steady, 0 if w in LEFT else 1])) for j, w in enumerate(WHEELS)
    ]
    # The ring drags a weak wheel a little faster than its own servo would turn it (it lands up to a tenth above
    # its efficacy), and its neighbour on the same side a little slower.
    assert change.efficacy - 0.03 <= ratios[k] <= change.efficacy + 0.12
    assert all(r > ratios[k] + 0.1 and r == pytest.approx(1.0, abs=0.1) for j, r in enumerate(ratios) if j != k)


def test_the_imu_mounting_error_rotates_the_measured_gravity() -> None:
    truth = SimRobot().readings().imu
    rotvec = (0.03, 0.0, 0.0)
    d = dataclasses.replace(draw(SPEC, 1, 10.0, "x"), imu_mount_rotvec_rad=rotvec)
    seen = mounted(truth, d.imu_mount_quat_wxyz())
    g_true, g_seen = np.asarray(truth.specific_force_m_s2), np.asarray(seen.specific_force_m_s2)
    angle = math.acos(float(np.dot(g_true, g_seen) / (np.linalg.norm(g_true) * np.linalg.norm(g_seen))))
    tilt = math.acos(float(np.dot(g_true, [0.0, 0.0, 1.0]) / np.linalg.norm(g_true)))
    assert angle == pytest.approx(0.03, abs=tilt + 1e-4)
    assert angle > 0.02
    assert np.linalg.norm(g_seen) == pytest.approx(np.linalg.norm(g_true))
    assert seen.free_acceleration_m_s2 == truth.free_acceleration_m_s2
    # Level and still, gravity tips towards +y in a sensor turned by +x: f_sensor = R_x(-0.03) f.
    level = ImuTruth((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5))
    turned = mounted(level, d.imu_mount_quat_wxyz())
    assert turned.specific_force_m_s2 == pytest.approx((0.0, 9.81 * math.sin(0.03), 9.81 * math.cos(0.03)))
    assert turned.rate_of_turn_rad_s == pytest.approx((0.0, 0.5 * math.sin(0.03), 0.5 * math.cos(0.03)))


def test_drawn_friction_and_mass_reach_the_model() -> None:
    d = dataclasses.replace(draw(SPEC, 4, 60.0, "x"), ground_friction=0.7, wheel_grip=0.6, payload_mass_kg=1.5)
    model = load_model(d.params(DEFAULT))
    floor = model.geom("ground")
    assert floor.friction[0] == pytest.approx(0.42)
    assert model.geom("wheel_fl_spoke0").friction[0] == pytest.approx(0.42)
    assert model.body("payload").mass[0] == pytest.approx(1.5)


def test_nominal_scenarios_and_the_default_mix_are_untouched() -> None:
    for name in scenarios.available():
        assert scenarios.load(name).randomise is None, name
    default = load_mix("default")
    assert all(entry.randomise is None for entry in (*default.train, *default.test))
    teleop = scenarios.load("teleop_mixed")
    assert teleop.timeline(7) == teleop.timeline(7, None)


def test_the_randomised_mix_keeps_the_default_held_out_runs() -> None:
    default, randomised = load_mix("default"), load_mix("randomised")
    assert set(default.test) <= set(randomised.test)
    specs = run_specs(randomised)
    assert all(s.scenario.randomise is not None for s in specs if s.split == "train")
    extra = [s for s in specs if s.split == "test" and s.scenario.randomise is not None]
    assert extra and all(s.scenario.label == "" and s.name.split("__")[0].endswith("_randomised") for s in extra)
    held_out = {s.name for s in specs if s.split == "test"}
    assert {f"{e.scenario}__s{seed}" for e in default.test for seed in e.seeds} <= held_out


def test_a_randomised_timeline_has_the_drawn_knocks_and_fast_yaw() -> None:
    teleop = scenarios.load("teleop_gentle")
    assert teleop.teleop is not None and teleop.teleop.max_yaw_rad_s < 1.0
    seed = next(s for s in range(100) if draw(SPEC, s, teleop.duration_s, teleop.name).knocks)
    d = draw(SPEC, seed, teleop.duration_s, teleop.name)
    events = teleop.timeline(seed, d)
    yaw = max(abs(e.drive.yaw_rad_s) for e in events if e.drive is not None)
    assert teleop.teleop.max_yaw_rad_s < yaw <= 1.0
    knocks = [e for e in events if e.fault is not None and e.fault.knock is not None]
    assert len(knocks) == len(d.knocks)


@pytest.mark.parametrize(
    ("block", "key"),
    [
        ("{wheel_efficacy: [0.9, 0.4]}", "randomise.wheel_efficacy"),
        ("{wheel_efficacy: [0.4, 1.0, 2.0]}", "randomise.wheel_efficacy"),
        ("{payload_mass_kg: [1.0, 9.0]}", "randomise.payload_mass_kg"),
        ("{p_slope: 2}", "randomise.p_slope"),
        ("{knock_force: [1, 2]}", "randomise.knock_force"),
        ("{held_out_efficacy: [0.3, 1.0], wheel_efficacy: [0.4, 1.0]}", "randomise.held_out_efficacy"),
        ("[0.4, 1.0]", "randomise"),
    ],
)
def test_a_malformed_randomise_block_is_a_config_error_naming_the_key(block: str, key: str) -> None:
    text = f"name: bad\nkind: static\nduration_s: 5\nrandomise: {block}\n"
    with pytest.raises(ConfigError) as caught:
        scenarios.loads(text, source="bad.yaml")
    assert any(f"bad.yaml: {key}" in p for p in caught.value.problems), caught.value.problems


def test_a_malformed_randomise_block_in_a_mix_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "bad_mix.yaml"
    path.write_text("name: bad_mix\ntrain:\n  - {scenario: a_static_circle, seeds: [1], randomise: {slope_deg: 3}}\n")
    with pytest.raises(ConfigError) as caught:
        load_mix(path)
    assert any("train[0].randomise.slope_deg" in p for p in caught.value.problems), caught.value.problems


def test_a_randomised_run_is_the_same_bytes_for_its_seed(tmp_path: Path) -> None:
    scenario = dataclasses.replace(scenarios.load("a_static_circle"), duration_s=4.0).randomised(SPEC)

    def files(out: str, seed: int) -> tuple[bytes, bytes]:
        result = generate_run(RunSpec(scenario, seed, "train"), tmp_path / out, motors=MotorsSettings())
        return (tmp_path / out / result.robot_log).read_bytes(), (tmp_path / out / result.truth).read_bytes()

    first = files("one", 3)
    assert first == files("two", 3)
    other = files("three", 4)
    assert other[0] != first[0] and other[1] != first[1]
