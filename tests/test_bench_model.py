"""The MuJoCo model of the GOAT: it compiles, rests stably, morphs with its winches and drives on its wheels.

Every simulation here is short and bounded; the shapes' tolerances are stated next to each assertion.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import mujoco
import numpy as np
import pytest

from bench.model import measure
from bench.model.build import load_model, make_data
from bench.model.mjcf import NAMES
from bench.model.params import DEFAULT
from bench.model.shapes import SHAPES

Controller = Callable[[object, object], None]


def _site_ids(model: object, names: tuple[str, ...]) -> list[int]:
    return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in names]


def _positions(model: object, data: object, names: tuple[str, ...]) -> np.ndarray:
    return np.array(data.site_xpos[_site_ids(model, names)])  # type: ignore[attr-defined]


def _motor_width_m(model: object, data: object) -> float:
    return measure.motor_width_m(model, data)  # type: ignore[arg-type]


def _ring_extents_m(model: object, data: object) -> tuple[float, float]:
    return measure.ring_extents_m(model, data)  # type: ignore[arg-type]


def _heading_rad(model: object, data: object) -> float:
    front, back = _positions(model, data, ("marker_front", "marker_back"))
    dx, dy = (front - back)[:2]
    return math.atan2(dy, dx)


def _centre_xy(model: object, data: object) -> np.ndarray:
    return _positions(model, data, NAMES.motor_sites)[:, :2].mean(axis=0)  # type: ignore[no-any-return]


def _run(model: object, data: object, seconds: float, controller: Controller | None = None) -> None:
    for _ in range(round(seconds / DEFAULT.timestep_s)):
        if controller is not None:
            controller(model, data)
        mujoco.mj_step(model, data)


def _reel_to(length_m: float | tuple[float, float]) -> Controller:
    """A winch position loop on the encoder (the actuator's activation), at the winches' full speed."""
    goal = np.broadcast_to(np.asarray(length_m, dtype=float), (2,))

    def control(_model: object, data: object) -> None:
        error = goal - data.act[4:6]  # type: ignore[attr-defined]
        speed = DEFAULT.winch_max_speed_m_s
        data.ctrl[4:6] = np.clip(5.0 * error, -speed, speed)  # type: ignore[attr-defined]

    return control


def _wheels(left_rad_s: float, right_rad_s: float) -> Controller:
    def control(_model: object, data: object) -> None:
        data.ctrl[0:4] = (left_rad_s, left_rad_s, right_rad_s, right_rad_s)  # type: ignore[attr-defined]

    return control


@pytest.fixture(scope="module")
def model() -> object:
    return load_model()


@pytest.fixture(scope="module")
def settled(model: object) -> object:
    """Data after 10 s at rest, with the rest run's stability record checked on the way."""
    data = make_data(model)
    markers = _site_ids(model, NAMES.markers)
    previous = np.array(data.site_xpos[markers])
    max_speed_m_s = 0.0
    late_max_speed_m_s = 0.0
    start = time.perf_counter()
    for step in range(round(10.0 / DEFAULT.timestep_s)):
        mujoco.mj_step(model, data)
        current = np.array(data.site_xpos[markers])
        assert np.isfinite(current).all(), f"non-finite marker position at t={data.time:.3f} s"
        speed = float(np.linalg.norm(current - previous, axis=1).max()) / DEFAULT.timestep_s
        max_speed_m_s = max(max_speed_m_s, speed)
        if step * DEFAULT.timestep_s > 2.0:
            late_max_speed_m_s = max(late_max_speed_m_s, speed)
        previous = current
    wall_s = time.perf_counter() - start
    print(f"\nreal-time factor at rest: {10.0 / wall_s:.1f} (10 simulated s in {wall_s:.2f} wall s)")
    # The built pose is not quite the loaded equilibrium (the cords are pre-stretched for the payload), so the
    # first moments ring; after 2 s the robot must be essentially still.
    assert max_speed_m_s < 3.0, f"marker speed {max_speed_m_s:.2f} m/s during settling"
    assert late_max_speed_m_s < 0.05, f"marker speed {late_max_speed_m_s:.3f} m/s after settling"
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    return data


@pytest.mark.timeout(20)
def test_model_compiles_with_the_named_interface(model: object) -> None:
    assert model.nu == 6  # type: ignore[attr-defined]
    for name in (*NAMES.markers, NAMES.imu_site, *NAMES.motor_sites):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) >= 0, name
    assert len(NAMES.markers) == 16
    for name in NAMES.wheel_actuators + NAMES.winch_actuators:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) >= 0, name
    wheel = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "wheel_fl")
    assert model.actuator_forcerange[wheel][1] == pytest.approx(4.1)  # type: ignore[attr-defined]
    assert model.actuator_ctrlrange[wheel][1] == pytest.approx(46.0 * 2 * math.pi / 60)  # type: ignore[attr-defined]
    assert model.actuator_dyntype[wheel] == mujoco.mjtDyn.mjDYN_FILTEREXACT  # type: ignore[attr-defined]


@pytest.mark.timeout(20)
def test_wheel_follows_its_goal_through_the_motor_lag(model: object) -> None:
    """With gravity off the wheel carries no load, so its velocity is the motor's lag alone: a step goal is not
    reached within a quarter of the time constant (first order: 22 %, with 0.2 rad/s of margin), and is held
    within 0.1 rad/s after five time constants."""
    data = make_data(model)
    model.opt.gravity[:] = 0.0  # type: ignore[attr-defined]
    try:
        wheel = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "wheel_fl")
        dof = model.jnt_dofadr[wheel]  # type: ignore[attr-defined]
        tau_s = DEFAULT.wheel_velocity_time_constant_s
        data.ctrl[0] = 2.0  # type: ignore[attr-defined]
        _run(model, data, tau_s / 4.0)
        assert data.qvel[dof] < 2.0 * (1.0 - math.exp(-0.25)) + 0.2  # type: ignore[attr-defined]
        _run(model, data, 5.0 * tau_s)
        assert data.qvel[dof] == pytest.approx(2.0, abs=0.1)  # type: ignore[attr-defined]
    finally:
        model.opt.gravity[:] = (0.0, 0.0, -DEFAULT.gravity_m_s2)  # type: ignore[attr-defined]


@pytest.mark.timeout(30)
def test_ten_seconds_at_rest_stay_finite_and_still(settled: object) -> None:
    assert np.isfinite(settled.qpos).all()  # type: ignore[attr-defined]


@pytest.mark.timeout(30)
def test_circle_is_about_one_metre_across(model: object, settled: object) -> None:
    front_back_m, left_right_m = _ring_extents_m(model, settled)
    # Tolerance ±5 cm: the payload's four cords pull the mounts in a little and the rods sag between wheels.
    assert front_back_m == pytest.approx(1.0, abs=0.05)
    assert left_right_m == pytest.approx(1.0, abs=0.05)
    # The motors sit at ±45°, so the paper's W is R·√2 in the circle; ±3 cm.
    assert _motor_width_m(model, settled) == pytest.approx(0.5 * math.sqrt(2.0), abs=0.03)


@pytest.mark.timeout(40)
def test_winches_morph_circle_to_rover_and_back(model: object) -> None:
    data = make_data(model)
    _run(model, data, 2.0)
    circle_w_m = _motor_width_m(model, data)
    _run(model, data, 9.0, _reel_to(DEFAULT.winch_rover_length_m))
    rover_w_m = _motor_width_m(model, data)
    front_back_m, _ = _ring_extents_m(model, data)
    # Rover: about 0.5 m wide at the motors (±5 cm), and longer than the circle, as a ring of fixed length must be.
    assert rover_w_m == pytest.approx(0.5, abs=0.05)
    assert front_back_m > 1.1
    _run(model, data, 9.0, _reel_to(float(model.actuator_actrange[4][1])))  # type: ignore[attr-defined]
    # Back to the circle within 2 cm.
    assert _motor_width_m(model, data) == pytest.approx(circle_w_m, abs=0.02)
    assert np.isfinite(data.qpos).all()  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def rover(model: object) -> object:
    """Data reeled from the circle to the rover and settled, for the driving tests to copy."""
    data = make_data(model)
    _run(model, data, 9.0, _reel_to(SHAPES["rover"]))
    return data


def _copy(model: object, data: object) -> object:
    copy = mujoco.MjData(model)
    mujoco.mj_copyData(copy, model, data)
    return copy


def _both(*controllers: Controller) -> Controller:
    def control(model: object, data: object) -> None:
        for controller in controllers:
            controller(model, data)

    return control


def _drive_forward_m(model: object, data: object, rim_m_s: float, shape: str, seconds: float) -> tuple[float, float]:
    """Distance driven along the starting heading with equal wheel commands at this rim speed, and the payload's
    lowest clearance on the way; the heading must hold."""
    start_xy = _centre_xy(model, data)
    heading = _heading_rad(model, data)
    wheel_rad_s = rim_m_s / DEFAULT.wheel_radius_m
    control = _both(_reel_to(SHAPES[shape]), _wheels(wheel_rad_s, wheel_rad_s))
    lowest_m = math.inf
    for _ in range(round(seconds / 0.1)):
        _run(model, data, 0.1, control)
        lowest_m = min(lowest_m, measure.payload_clearance_m(model, data))  # type: ignore[arg-type]
    travel = _centre_xy(model, data) - start_xy
    assert abs(math.remainder(_heading_rad(model, data) - heading, 2.0 * math.pi)) < 0.2
    return float(travel @ np.array([math.cos(heading), math.sin(heading)])), lowest_m


@pytest.fixture(scope="module")
def intermediate(model: object, rover: object) -> object:
    """Data reeled on from the rover to the intermediate shape and settled."""
    data = _copy(model, rover)
    _run(model, data, 8.0, _reel_to(SHAPES["intermediate"]))
    return data


_INTERMEDIATE_ON_THE_FLOOR = (
    "known defect: reeled on past the rover, the saddle deepens until the ring's side nodes, and with them the "
    "winch fairleads and the payload, reach the floor (front and back lobes ~0.44 m up, mounts at 0.18 m)"
)


@pytest.mark.parametrize(
    "shape",
    [
        "circle",
        "rover",
        pytest.param("intermediate", marks=pytest.mark.xfail(strict=True, reason=_INTERMEDIATE_ON_THE_FLOOR)),
    ],
)
@pytest.mark.timeout(30)
def test_payload_clears_the_floor_at_rest(
    model: object, settled: object, rover: object, intermediate: object, shape: str
) -> None:
    data = {"circle": settled, "rover": rover, "intermediate": intermediate}[shape]
    # The paper's payload hangs inside the frame on its tendons; 1 cm is well above contact noise. (The sphere
    # may touch: it rolls, and the paper's sphere carries its payload at the bottom of the ball.)
    clearance_m = measure.payload_clearance_m(model, data)  # type: ignore[arg-type]
    assert clearance_m > 0.01, f"payload {clearance_m * 100:.1f} cm above the floor"


@pytest.mark.timeout(30)
def test_equal_wheel_commands_drive_the_rover_forward(model: object, rover: object) -> None:
    # 0.3 m/s at the rim for 4 s. The rover is the paper's driving mode, its wheels within ~15 degrees of the
    # driving direction, so after spin-up and some slip it covers well over half of the 1.2 m (the model: ~1 m),
    # and the payload stays off the floor while it bounces on its cords (the model: > 4 cm).
    data = _copy(model, rover)
    forward_m, lowest_m = _drive_forward_m(model, data, 0.3, "rover", 4.0)
    assert forward_m > 0.6, f"drove {forward_m:.3f} m forward"
    assert lowest_m > 0.01, f"payload down to {lowest_m * 100:.1f} cm above the floor while driving"


@pytest.mark.timeout(30)
def test_equal_wheel_commands_drive_the_circle_forward_with_scrub(model: object) -> None:
    data = make_data(model)
    _run(model, data, 1.0)
    # The circle is the turning mode: its wheels roll along the ring, 45 degrees off the driving direction, so it
    # still drives straight, but scrubbing, at a bit under half of the rim speed (0.36 m/s for 3 s here).
    forward_m, lowest_m = _drive_forward_m(model, data, 0.36, "circle", 3.0)
    assert forward_m > 0.3, f"drove {forward_m:.3f} m forward"
    assert lowest_m > 0.01, f"payload down to {lowest_m * 100:.1f} cm above the floor while driving"


def _yaw_ratio(model: object, data: object, rim_m_s: float, shape: str) -> float:
    """Yaw rate over its kinematic prediction 2v/W, with the left wheels backward and the right forward at rim
    speed v; measured over 2 s after 1 s of spin-up."""
    wheel_rad_s = rim_m_s / DEFAULT.wheel_radius_m
    control = _both(_reel_to(SHAPES[shape]), _wheels(-wheel_rad_s, wheel_rad_s))
    _run(model, data, 1.0, control)
    width_m = _motor_width_m(model, data)
    start_s = float(data.time)  # type: ignore[attr-defined]
    previous = _heading_rad(model, data)
    turned_rad = 0.0
    for _ in range(20):
        _run(model, data, 0.1, control)
        heading = _heading_rad(model, data)
        turned_rad += math.remainder(heading - previous, 2.0 * math.pi)
        previous = heading
    rate_rad_s = turned_rad / (float(data.time) - start_s)  # type: ignore[attr-defined]
    return rate_rad_s / (2.0 * rim_m_s / width_m)


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.timeout(30)
def test_circle_yaws_the_commanded_way_at_over_half_the_kinematic_rate(model: object, direction: float) -> None:
    data = make_data(model)
    _run(model, data, 1.0)
    # Positive yaw (counter-clockwise seen from above) needs the right wheels forward and the left ones back.
    # The circle's wheels roll along the ring, so yawing in place is rolling, not scrub: pure rolling gives
    # 2v/(2R) = 71 % of 2v/W (motors at R = 0.5 m, W = R·√2); the model gives ~60 % at v = 0.06-0.15 m/s.
    # With the wheels built rolling along x (before), the square footprint skid-steered at 34-39 %.
    ratio = _yaw_ratio(model, data, 0.15 * direction, "circle")
    assert ratio > 0.5, f"yawed at {ratio:.0%} of 2v/W"


@pytest.mark.timeout(30)
def test_rover_yaws_the_commanded_way(model: object, rover: object) -> None:
    # The rover skid-steers on a footprint ~1.5x longer than wide: ~33-38 % of 2v/W at v = 0.06-0.15 m/s, with the
    # payload off the floor (20-29 % while it still dragged on the floor; with the wheels built rolling along x,
    # they stood nearly radial in the rover and it turned at 1-2 %).
    ratio = _yaw_ratio(model, _copy(model, rover), 0.15, "rover")
    assert ratio > 0.25, f"yawed at {ratio:.0%} of 2v/W"


@pytest.mark.timeout(40)
def test_winches_alone_visit_every_named_shape_continuously_and_stably(model: object) -> None:
    """One 60 s run: circle -> rover -> intermediate -> sphere -> rover -> circle -> rest, winches only.

    Each leg reels at full winch speed from the previous shape and then waits; the shape is measured at the end
    of the leg, which is the stated time within which it must be reached. All along, every marker must stay
    finite and slower than 3 m/s (no snap or jump between shapes), and at the end of each leg slower than
    5 cm/s (the shape is a rest state, not a moment in a swing).
    """
    legs = (
        ("circle", 2.0),
        ("rover", 10.0),  # 6 s of reeling at 0.1 m/s, then 4 s to settle
        ("intermediate", 6.0),
        ("sphere", 8.0),
        ("rover", 12.0),
        ("circle", 10.0),
        ("circle", 12.0),
    )
    assert sum(seconds for _, seconds in legs) == pytest.approx(60.0)
    data = make_data(model)
    markers = _site_ids(model, NAMES.markers)
    previous = np.array(data.site_xpos[markers])  # type: ignore[attr-defined]
    measured: dict[str, list[tuple[float, measure.MarkerExtents, bool]]] = {}
    for name, seconds in legs:
        control = _reel_to(SHAPES[name])
        steps = round(seconds / DEFAULT.timestep_s)
        late_speed_m_s = 0.0
        for step in range(steps):
            control(model, data)
            mujoco.mj_step(model, data)
            current = np.array(data.site_xpos[markers])  # type: ignore[attr-defined]
            assert np.isfinite(current).all(), f"non-finite marker at t={data.time:.2f} s"  # type: ignore[attr-defined]
            speed_m_s = float(np.linalg.norm(current - previous, axis=1).max()) / DEFAULT.timestep_s
            assert speed_m_s < 3.0, f"marker at {speed_m_s:.2f} m/s at t={data.time:.2f} s on the way to {name}"  # type: ignore[attr-defined]
            if step * DEFAULT.timestep_s > seconds - 0.5:
                late_speed_m_s = max(late_speed_m_s, speed_m_s)
            previous = current
        assert late_speed_m_s < 0.05, f"{name} not at rest: markers at {late_speed_m_s:.3f} m/s"
        extents = measure.marker_extents(model, data)  # type: ignore[arg-type]
        entry = (_motor_width_m(model, data), extents, measure.is_sphere(model, data))  # type: ignore[arg-type]
        measured.setdefault(name, []).append(entry)
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0  # type: ignore[attr-defined]

    for w_m, extents, sphere in measured["circle"]:
        # Flat and W = R·√2 within 3 cm, also after the whole tour.
        assert w_m == pytest.approx(0.5 * math.sqrt(2.0), abs=0.03)
        assert extents.height_m < 0.08
        assert not sphere
    for w_m, extents, sphere in measured["rover"]:
        # The paper's rover width 0.5 m within 3 cm both on the way in and on the way back out of the sphere;
        # long and flat-ish.
        assert w_m == pytest.approx(0.5, abs=0.03)
        assert extents.principal_m[0] > 1.1
        assert extents.roundness < 0.3
        assert not sphere
    ((w_m, extents, sphere),) = measured["intermediate"]
    # Between rover and sphere in every measure: narrower than the rover, taller, rounder, but not round.
    assert w_m < 0.45
    assert extents.height_m > 0.3
    assert 0.3 < extents.roundness < 0.6
    assert not sphere
    ((w_m, extents, sphere),) = measured["sphere"]
    print(f"\nsphere: extents {np.round(extents.principal_m, 3)} m, roundness {extents.roundness:.2f}")
    assert sphere, f"not a sphere: extents {extents.principal_m}, height {extents.height_m:.3f} m"
    assert extents.principal_m[0] < 0.7  # a ball about 0.5 m across, not a big ring


@pytest.mark.timeout(20)
def test_shape_table_is_within_the_winch_range(model: object) -> None:
    low, high = model.actuator_actrange[4]  # type: ignore[attr-defined]
    for name, lengths in SHAPES.items():
        for length_m in lengths:
            assert low <= length_m <= high + 1e-9, name
    assert SHAPES["circle"][0] == pytest.approx(high)
    ordered = [SHAPES[n][0] for n in ("circle", "rover", "intermediate", "sphere")]
    assert ordered == sorted(ordered, reverse=True)
