"""The controller's pieces: the feedforward PID with wind-down (eqs. 2-3), width W (eq. 5), mixing (eq. 4), limits."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.dynamixel.settings import WheelsSettings
from goatd.base.contract import (
    ANGULAR_VELOCITY_SLICE,
    FRAME_POINTS,
    LINEAR_VELOCITY_SLICE,
    N_OUTPUTS,
    WIDTH_LEFT_POINTS,
    WIDTH_RIGHT_POINTS,
)
from goatd.base.errors import ConfigError, GoatdError
from goatd.base.layout import WHEELS
from goatd.control import ControlError
from goatd.control.gains import PAPER_GAINS, TUNED_GAINS, PidGainsSettings
from goatd.control.heading import HEADING_OFF, HeadingHold, HeadingTerms
from goatd.control.mixing import (
    RateLimiter,
    WheelMixer,
    WidthSource,
    clamp_command,
    estimated_width_m,
    limit_speed,
    mix,
    to_wheels,
    unmix,
)
from goatd.control.pid import PidLoop, VelocityPid, estimated_velocities
from goatd.control.settings import SHAPE_NAMES, ControlSettings, rim_speed_limit_m_s
from goatd.daemon import config

T = 0.05  # the paper's 20 Hz step
MINIMAL = "robot:\n  id: bench-1\n"
DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "config" / "goatd.yaml"


def loop(kp: float, ki: float, kd: float, *, alpha: float = 0.9, limit: float = 100.0, tau: float = 0.0) -> PidLoop:
    return PidLoop(
        PidGainsSettings(kp=kp, ki=ki, kd=kd, integral_limit=limit),
        wind_down=alpha,
        reference_period_s=T,
        max_dt_s=5 * T,
        derivative_filter_s=tau,
    )


def paper_eq3(
    commands: list[float], measured: list[float], *, kp: float, ki: float, kd: float, alpha: float
) -> list[float]:
    """Eq. 3 written out literally, sum and all, with the derivative on the measurement (as implemented)."""
    out = []
    errors = [r - v for r, v in zip(commands, measured, strict=True)]
    for k, (r, e) in enumerate(zip(commands, errors, strict=True)):
        leaky = sum(errors[i] * alpha ** (k - i) for i in range(k + 1))
        d = 0.0 if k == 0 else -(measured[k] - measured[k - 1])
        out.append(r + kp * e + ki * leaky + kd * d)
    return out


# --- PID ----------------------------------------------------------------------------------------------------


def test_at_the_reference_rate_the_loop_is_eq3_exactly() -> None:
    rng = np.random.default_rng(3)
    commands = list(rng.uniform(-0.4, 0.4, 60))
    measured = list(rng.uniform(-0.4, 0.4, 60))
    pid = loop(0.7, 0.2, 0.3, alpha=0.9)
    got = [pid.update(r, v, T).output for r, v in zip(commands, measured, strict=True)]
    assert got == pytest.approx(paper_eq3(commands, measured, kp=0.7, ki=0.2, kd=0.3, alpha=0.9), abs=1e-12)


def test_wind_down_forgets_past_errors_geometrically() -> None:
    pid = loop(0.0, 1.0, 0.0, alpha=0.8)
    pid.update(1.0, 0.0, T)  # one error of 1, then none
    terms = [pid.update(0.5, 0.5, T).integral for _ in range(5)]
    assert terms == pytest.approx([0.8**k for k in range(1, 6)])


def test_wind_down_bounds_the_integral_without_a_clamp() -> None:
    alpha = 0.9
    pid = loop(0.0, 1.0, 0.0, alpha=alpha)
    for _ in range(400):
        terms = pid.update(1.0, 0.0, T)
    assert terms.integral == pytest.approx(1.0 / (1.0 - alpha))  # e / (1 - α), not growing without bound


def test_alpha_one_is_a_plain_sum() -> None:
    pid = loop(0.0, 0.1, 0.0, alpha=1.0)
    for _ in range(30):
        terms = pid.update(1.0, 0.0, T)
    assert terms.integral == pytest.approx(3.0)


def test_same_behaviour_in_time_at_100_hz() -> None:
    slow, fast = loop(1.0, 0.05, 0.0, alpha=0.95), loop(1.0, 0.05, 0.0, alpha=0.95)
    for _ in range(40):  # 2 s of a constant error
        a = slow.update(0.3, 0.1, T)
    for _ in range(200):
        b = fast.update(0.3, 0.1, T / 5)
    assert b.integral == pytest.approx(a.integral, rel=1e-9)
    # and the forgetting time constant is the same: 1 s of no error at either rate
    for _ in range(20):
        a = slow.update(0.1, 0.1, T)
    for _ in range(100):
        b = fast.update(0.1, 0.1, T / 5)
    assert b.integral == pytest.approx(a.integral, rel=1e-9)


def test_derivative_on_the_measurement_has_no_setpoint_kick() -> None:
    pid = loop(0.0, 0.0, 1.0)
    pid.update(0.0, 0.0, T)
    step = pid.update(0.4, 0.0, T)  # the command jumps, the robot has not moved yet
    assert step.derivative == 0.0
    assert step.output == 0.4  # pure feed-forward: eq. 3's K_d (e_k - e_k-1) would add 0.4 here
    moving = pid.update(0.4, 0.1, T)
    assert moving.derivative == pytest.approx(-0.1)  # damps the robot's own acceleration


def test_derivative_is_rescaled_by_dt_and_filtered_when_asked() -> None:
    pid = loop(0.0, 0.0, 1.0)
    pid.update(0.2, 0.0, T / 5)
    assert pid.update(0.2, 0.02, T / 5).derivative == pytest.approx(-0.1)  # 0.02 in 10 ms = 0.1 per 50 ms
    filtered = loop(0.0, 0.0, 1.0, tau=0.05)
    filtered.update(0.2, 0.0, T)
    first = filtered.update(0.2, 0.1, T).derivative
    assert first == pytest.approx(-0.05)  # β = dt / (τ + dt) = 0.5 of the raw -0.1


def test_first_tick_after_reset_has_no_derivative() -> None:
    pid = loop(0.0, 0.0, 1.0)
    pid.update(0.0, 5.0, T)
    pid.reset()
    assert pid.update(0.0, -5.0, T).derivative == 0.0
    assert pid.integral_sum == 0.0


def test_anti_windup_clamps_the_integral_term() -> None:
    pid = loop(0.0, 0.5, 0.0, alpha=1.0, limit=0.2)
    for _ in range(100):
        terms = pid.update(1.0, 0.0, T)
    assert terms.integral == pytest.approx(0.2)
    # clamped on the state, not only on the output: the term falls as soon as the error turns
    assert pid.update(0.0, 0.1, T).integral == pytest.approx(0.2 - 0.5 * 0.1)
    negative = loop(0.0, 0.5, 0.0, alpha=1.0, limit=0.2)
    for _ in range(100):
        terms = negative.update(-1.0, 0.0, T)
    assert terms.integral == pytest.approx(-0.2)


def test_zero_integral_gain_keeps_no_state() -> None:
    pid = loop(1.0, 0.0, 0.0, alpha=1.0)
    for _ in range(10):
        pid.update(1.0, 0.0, T)
    assert pid.integral_sum == 0.0


def test_late_tick_integrates_at_most_max_dt_and_skips_the_derivative() -> None:
    pid = loop(0.0, 1.0, 1.0, alpha=1.0)
    pid.update(1.0, 0.0, T)
    late = pid.update(1.0, 0.5, 10.0)  # the loop stalled for 10 s
    assert pid.late_ticks == 1
    assert late.derivative == 0.0
    assert late.integral == pytest.approx(1.0 + 0.5 * 5)  # max_dt = 5 reference steps


def test_non_finite_measurement_gives_feedforward_and_the_decayed_integral() -> None:
    pid = loop(1.0, 1.0, 1.0, alpha=0.5)
    pid.update(1.0, 0.0, T)
    terms = pid.update(0.3, math.nan, T)
    assert (terms.proportional, terms.derivative) == (0.0, 0.0)
    assert terms.integral == pytest.approx(0.5)
    assert terms.output == pytest.approx(0.8)
    assert pid.invalid_measurements == 1
    assert math.isfinite(pid.update(0.3, 0.3, T).output)  # no NaN left in the state


@pytest.mark.parametrize("dt", [0.0, -0.05, math.nan, math.inf])
def test_bad_dt_is_refused(dt: float) -> None:
    with pytest.raises(ControlError):
        loop(1, 0, 0).update(0.1, 0.0, dt)


def test_non_finite_command_is_refused_as_a_goatd_error() -> None:
    with pytest.raises(GoatdError):
        loop(1, 0, 0).update(math.nan, 0.0, T)


def paper_pid(*, pid_enabled: bool = True, zero_command_idle: bool = True) -> VelocityPid:
    settings = dataclasses.replace(ControlSettings(), pid_enabled=pid_enabled, zero_command_idle=zero_command_idle)
    return VelocityPid.from_settings(settings)


def test_pid_off_is_feedforward_only() -> None:
    pid = paper_pid(pid_enabled=False)
    for _ in range(10):
        out = pid.update(0.3, -0.5, 0.0, 0.0, T)
        assert (out.lin.output, out.yaw.output, out.mode) == (0.3, -0.5, "feedforward")
        assert out.lin.correction == 0.0


def test_paper_gains_step_response() -> None:
    pid = paper_pid()
    first = pid.update(0.4, 0.0, 0.0, 0.0, T)
    # forward 1 / 0 / 0.1: u = 0.4 + 1·0.4; yaw 1 / 0.01 / 0.01 with zero error: u = 0
    assert first.lin.output == pytest.approx(0.8)
    assert first.yaw.output == 0.0
    # the robot responds: derivative on the measured rise, P on the remaining error
    second = pid.update(0.4, 0.0, 0.3, 0.0, T)
    assert second.lin.output == pytest.approx(0.4 + 0.1 - 0.1 * 0.3)
    # a yaw error, held: the integral winds up at 0.01 per step, winding down by the profile's α
    alpha = PAPER_GAINS.wind_down
    for _ in range(3):
        out = pid.update(0.0, 1.0, 0.0, 0.5, T)
    assert out.yaw.integral == pytest.approx(0.01 * 0.5 * (1 + alpha + alpha**2))


def test_zero_command_idles_both_loops() -> None:
    pid = paper_pid()
    for _ in range(5):
        pid.update(0.4, 0.5, 0.1, 0.1, T)
    idle = pid.update(0.0, 0.0, 0.02, -0.01, T)  # estimator noise at rest
    assert (idle.lin.output, idle.yaw.output, idle.mode) == (0.0, 0.0, "idle")
    assert pid.yaw.integral_sum == 0.0
    literal = paper_pid(zero_command_idle=False)
    assert literal.update(0.0, 0.0, 0.02, 0.0, T).lin.output == pytest.approx(-0.02)


def test_a_yaw_command_changing_sign_starts_the_yaw_integral_afresh() -> None:
    """A turn's sum is what the turn's slip took; kept, it turns the robot on after the turn command ends."""
    pid = paper_pid()
    for _ in range(40):
        pid.update(0.3, 0.5, 0.3, 0.3, T)  # turning left, 0.2 rad/s short
    assert pid.yaw.integral_sum > 5.0
    straight = pid.update(0.3, 0.0, 0.3, 0.3, T)  # told to stop turning: the sum restarts from this tick's error
    assert pid.yaw.integral_sum == pytest.approx(-0.3) and straight.yaw.integral == pytest.approx(0.01 * -0.3)
    # The same sign at another size keeps it: only a sign (or to or from zero) tells a different command.
    for _ in range(40):
        pid.update(0.3, 0.5, 0.3, 0.3, T)
    before = pid.yaw.integral_sum
    pid.update(0.3, 0.2, 0.3, 0.3, T)
    assert pid.yaw.integral_sum == pytest.approx(before * PAPER_GAINS.wind_down - 0.1)
    pid.update(0.3, -0.2, 0.3, 0.3, T)  # turning the other way
    assert pid.yaw.integral_sum == pytest.approx(-0.5)
    # Off: eq. 3's sum runs on across the commands.
    literal = VelocityPid.from_settings(dataclasses.replace(ControlSettings(), integral_reset_on_sign_change=False))
    for _ in range(40):
        literal.update(0.3, 0.5, 0.3, 0.3, T)
    kept = literal.yaw.integral_sum
    literal.update(0.3, 0.0, 0.3, 0.3, T)
    assert literal.yaw.integral_sum == pytest.approx(kept * PAPER_GAINS.wind_down - 0.3)


def test_a_drift_at_a_zero_yaw_command_keeps_its_integral_through_heading_holds_corrections() -> None:
    """Heading hold's correction crosses zero as it steers; the operator's yaw command, zero, does not: the yaw
    loop's sum is the one it would be without the reset."""
    with_reset, without = heading_pid(), heading_pid(integral_reset_on_sign_change=False)
    corrections = []
    for k in range(200):
        estimate = 0.05 * math.cos(0.2 * k)  # the heading swings both ways, so the hold steers both ways
        out = with_reset.update(0.3, 0.0, 0.3, estimate, T)
        without.update(0.3, 0.0, 0.3, estimate, T)
        corrections.append(out.heading.correction_rad_s)
        assert with_reset.yaw.integral_sum == without.yaw.integral_sum
    assert min(corrections) < 0.0 < max(corrections) and abs(with_reset.yaw.integral_sum) > 0.01


def test_zero_yaw_command_alone_still_corrects_yaw() -> None:
    """The paper's broken-wheel run: yaw command 0 while driving; the yaw loop fights the veer."""
    out = paper_pid().update(0.4, 0.0, 0.4, -0.2, T)
    assert out.mode == "pid"
    assert out.yaw.output == pytest.approx(0.2 + 0.01 * 0.2)


def test_estimated_velocities_from_outputs() -> None:
    outputs = np.zeros(N_OUTPUTS)
    outputs[LINEAR_VELOCITY_SLICE] = (0.3, 0.05, 0.0)
    outputs[ANGULAR_VELOCITY_SLICE] = (0.01, 0.02, 0.7)
    assert estimated_velocities(outputs) == pytest.approx((0.3, 0.7))
    with pytest.raises(ControlError):
        estimated_velocities(outputs[:40])


# --- width --------------------------------------------------------------------------------------------------


def outputs_with_points(left: list[tuple[float, float, float]], right: list[tuple[float, float, float]]) -> np.ndarray:
    outputs = np.full(N_OUTPUTS, 99.0)  # points not used by eq. 5 must not matter
    points = outputs[:36].reshape(12, 3)
    for index, p in zip(WIDTH_LEFT_POINTS, left, strict=True):
        points[index] = p
    for index, p in zip(WIDTH_RIGHT_POINTS, right, strict=True):
        points[index] = p
    return outputs


def test_width_is_the_distance_between_the_side_means() -> None:
    assert [FRAME_POINTS[i] for i in WIDTH_LEFT_POINTS] == ["marker_rod_a_0", "marker_rod_a_2"]
    outputs = outputs_with_points([(0.3, 0.25, 0.0), (-0.3, 0.35, 0.1)], [(-0.3, -0.2, 0.0), (0.3, -0.2, 0.1)])
    assert estimated_width_m(outputs) == pytest.approx(0.5)
    assert estimated_width_m(list(outputs)) == pytest.approx(0.5)


def width_source(mode: str = "estimated") -> WidthSource:
    return WidthSource(mode=mode, fixed_width_m=0.5, fallback_width_m=0.45, min_width_m=0.1, max_width_m=1.5)


def test_bad_width_keeps_the_last_good_one_or_falls_back() -> None:
    source = width_source()
    nan_outputs = np.full(N_OUTPUTS, math.nan)
    assert (source.update(nan_outputs).width_m, source.update(nan_outputs).origin) == (0.45, "fallback")
    good = outputs_with_points([(0, 0.35, 0)] * 2, [(0, -0.35, 0)] * 2)
    assert source.update(good).width_m == pytest.approx(0.7)
    reading = source.update(nan_outputs)
    assert reading.width_m == pytest.approx(0.7)
    assert (reading.origin, reading.rejected) == ("last_good", True)
    huge = outputs_with_points([(0, 5, 0)] * 2, [(0, -5, 0)] * 2)
    assert source.update(huge).origin == "last_good"  # implausible is treated like non-finite
    assert source.update(None).origin == "last_good"
    assert source.rejected == 5


def test_fixed_width_ignores_the_estimate() -> None:
    source = width_source("fixed")
    assert source.update(np.full(N_OUTPUTS, math.nan)).width_m == 0.5
    assert source.update(None).origin == "fixed"
    with pytest.raises(ControlError):
        width_source("measured")


# --- mixing and limits --------------------------------------------------------------------------------------


def test_mixing_signs_and_wheel_order() -> None:
    left, right = mix(0.0, 1.0, 0.5)  # positive yaw: counter-clockwise from above, turning left
    assert (left, right) == (-0.25, 0.25)
    wheels = dict(zip(WHEELS, to_wheels(left, right), strict=True))
    assert wheels == {"front_left": -0.25, "rear_left": -0.25, "rear_right": 0.25, "front_right": 0.25}
    assert mix(0.3, 0.0, 0.7) == (0.3, 0.3)


def test_command_clamp() -> None:
    got = clamp_command(0.9, -3.0, 0.4, 1.0)
    assert (got.lin_m_s, got.yaw_rad_s, got.clamped) == (0.4, -1.0, True)
    assert not clamp_command(0.1, 0.2, 0.4, 1.0).clamped
    with pytest.raises(ControlError):
        clamp_command(math.inf, 0.0, 0.4, 1.0)


def test_speed_limit_keeps_the_curvature() -> None:
    left, right, saturated = limit_speed(0.5, 1.5, 0.75)
    assert saturated
    assert (left, right) == pytest.approx((0.25, 0.75))
    assert limit_speed(0.1, -0.2, 0.75) == (0.1, -0.2, False)


def test_acceleration_limit_ramps_both_sides_together() -> None:
    mixer = WheelMixer(speed_limit_m_s=0.8, accel_limit_m_s2=1.0, max_dt_s=0.25)
    first = mixer.step(0.4, 0.0, 0.5, T)
    assert (first.left_m_s, first.right_m_s) == pytest.approx((0.05, 0.05))
    assert first.accel_limited
    turn = WheelMixer(speed_limit_m_s=0.8, accel_limit_m_s2=1.0, max_dt_s=0.25)
    step = turn.step(0.2, 1.0, 0.4, T)  # target (0, 0.4): the right side gets the whole 0.05, the left none
    assert (step.left_m_s, step.right_m_s) == pytest.approx((0.0, 0.05))
    for _ in range(20):
        cmd = mixer.step(0.4, 0.0, 0.5, T)
    assert (cmd.left_m_s, cmd.accel_limited) == (0.4, False)
    assert cmd.wheels_m_s == (0.4, 0.4, 0.4, 0.4)


def test_late_tick_cannot_jump_the_wheels() -> None:
    mixer = WheelMixer(speed_limit_m_s=0.8, accel_limit_m_s2=1.0, max_dt_s=0.25)
    assert mixer.step(0.8, 0.0, 0.5, 3.0).left_m_s == pytest.approx(0.25)


def test_ramp_to_zero_decelerates_at_the_limit() -> None:
    mixer = WheelMixer(speed_limit_m_s=0.8, accel_limit_m_s2=1.0, max_dt_s=0.25)
    mixer.reset(0.3, 0.1)
    speeds = []
    for _ in range(8):
        cmd = mixer.ramp_to_zero(T)
        speeds.append((cmd.left_m_s, cmd.right_m_s))
    assert speeds[0] == pytest.approx((0.25, 0.1 * 0.25 / 0.3))  # together: the curvature holds while stopping
    assert speeds[-1] == (0.0, 0.0)
    assert mixer.ramp_to_zero(T).accel_limited is False


def test_morph_rate_limit_moves_each_tendon_on_its_own() -> None:
    winches = RateLimiter((1.12, 1.12), 0.05, max_dt_s=0.25, coupled=False)
    assert winches.update((0.63, 1.13), 1.0) == pytest.approx((1.12 - 0.0125, 1.13))
    with pytest.raises(ControlError):
        winches.update((0.63,), 0.05)


def test_mixer_refuses_nonsense() -> None:
    mixer = WheelMixer(speed_limit_m_s=0.8, accel_limit_m_s2=1.0, max_dt_s=0.25)
    with pytest.raises(ControlError):
        mixer.step(math.nan, 0.0, 0.5, T)
    with pytest.raises(ControlError):
        mixer.step(0.1, 0.0, 0.0, T)
    with pytest.raises(ControlError):
        unmix(0.1, 0.2, 0.0)


finite = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)
widths = st.floats(min_value=0.1, max_value=1.5)


@given(finite, finite, widths)
def test_unmix_inverts_mix(lin: float, yaw: float, width: float) -> None:
    assert unmix(*mix(lin, yaw, width), width) == pytest.approx((lin, yaw), abs=1e-9)


@given(st.floats(-0.4, 0.4), st.floats(-1.0, 1.0), widths)
def test_unsaturated_wheels_reach_the_mix_and_unmix_to_the_command(lin: float, yaw: float, width: float) -> None:
    mixer = WheelMixer(speed_limit_m_s=2.0, accel_limit_m_s2=1.0, max_dt_s=0.25)
    for _ in range(60):  # 3 s at 1 m/s² is enough for any change of at most 2·(0.4 + 0.75) m/s
        cmd = mixer.step(lin, yaw, width, T)
    assert not cmd.saturated and not cmd.accel_limited
    assert unmix(cmd.left_m_s, cmd.right_m_s, width) == pytest.approx((lin, yaw), abs=1e-9)


@settings(max_examples=200)
@given(
    st.lists(st.tuples(finite, finite, widths, st.floats(min_value=1e-3, max_value=1.0)), min_size=1, max_size=30),
    st.floats(min_value=0.05, max_value=1.0),
    st.floats(min_value=0.1, max_value=5.0),
)
def test_limits_are_never_exceeded(ticks: list[tuple[float, float, float, float]], limit: float, accel: float) -> None:
    max_dt = 0.25
    mixer = WheelMixer(speed_limit_m_s=limit, accel_limit_m_s2=accel, max_dt_s=max_dt)
    previous = (0.0, 0.0)
    for lin, yaw, width, dt in ticks:
        cmd = mixer.step(lin, yaw, width, dt)
        for before, now in zip(previous, (cmd.left_m_s, cmd.right_m_s), strict=True):
            assert abs(now) <= limit + 1e-12
            assert abs(now - before) <= accel * min(dt, max_dt) + 1e-12
        assert cmd.wheels_m_s == to_wheels(cmd.left_m_s, cmd.right_m_s)
        previous = (cmd.left_m_s, cmd.right_m_s)


@given(finite, finite, widths)
def test_speed_limit_keeps_direction(lin: float, yaw: float, width: float) -> None:
    left, right = mix(lin, yaw, width)
    limited_left, limited_right, _ = limit_speed(left, right, 0.5)
    # same ratio (cross product zero) and same signs
    assert limited_left * right - limited_right * left == pytest.approx(0.0, abs=1e-9)
    assert limited_left * left >= 0.0 and limited_right * right >= 0.0


# --- settings -----------------------------------------------------------------------------------------------


def test_defaults_are_the_papers() -> None:
    control = config.loads(MINIMAL).control
    gains = control.gains
    assert control.profile == "paper" and (control.forward, control.yaw) == (None, None)
    assert (gains.forward.kp, gains.forward.ki, gains.forward.kd) == (1.0, 0.0, 0.1)
    assert (gains.yaw.kp, gains.yaw.ki, gains.yaw.kd) == (1.0, 0.01, 0.01)
    assert (gains.forward.integral_limit, gains.yaw.integral_limit) == (0.2, 0.5)
    assert not control.heading_hold
    assert control.rate_hz == 20.0
    assert (control.max_lin_m_s, control.max_yaw_rad_s, control.command_timeout_s) == (0.4, 1.0, 0.5)
    assert (control.width_mode, control.fixed_width_m) == ("estimated", 0.5)
    assert control.pid_enabled


def test_default_shapes_are_the_simulated_robots() -> None:
    from bench.model.shapes import SHAPES

    shapes = config.loads(MINIMAL).control.shapes
    assert set(SHAPES) == set(SHAPE_NAMES)
    for name in SHAPE_NAMES:
        assert shapes.tendons_m(name) == pytest.approx(SHAPES[name], abs=1e-3)


def test_100_hz_is_allowed() -> None:
    control = config.loads(MINIMAL + "control:\n  rate_hz: 100\n").control
    assert control.period_s == pytest.approx(0.01)
    assert VelocityPid.from_settings(control).forward.max_dt_s == pytest.approx(0.05)


def problems_of(text: str) -> list[str]:
    with pytest.raises(ConfigError) as info:
        config.loads(MINIMAL + text, source="t.yaml")
    return info.value.problems


def test_cross_field_problems() -> None:
    found = problems_of(
        "control:\n  min_width_m: 0.6\n  max_width_m: 0.5\n  command_timeout_s: 0.05\n"
        "  imu_stop_s: 0.01\n  max_wheel_speed_m_s: 0.3\n  shapes:\n    sphere: [0.2, 0.63]\n    rover: [1.1]\n"
    )
    assert found == [
        "t.yaml: control.shapes.rover: expected two tendon lengths [left, right], found 1 value(s)",
        "t.yaml: control.min_width_m: expected < max_width_m 0.5, found 0.6",
        "t.yaml: control.max_lin_m_s: expected at most max_wheel_speed_m_s 0.3, found 0.4",
        "t.yaml: control.command_timeout_s: expected >= two control periods (0.1 s), found 0.05",
        "t.yaml: control.imu_stop_s: expected at least imu_stale_s 0.05, found 0.01",
        "t.yaml: control.shapes.sphere: expected tendon lengths in [0.5, 1.8] m, found [0.2, 0.63]",
    ]
    assert problems_of("control:\n  fallback_width_m: 2.0\n") == [
        "t.yaml: control.fallback_width_m: expected a plausible width in [0.1, 1.5] m, found 2.0"
    ]
    assert problems_of("control:\n  width_mode: measured\n") == [
        "t.yaml: control.width_mode: expected one of estimated, fixed, found 'measured'"
    ]


def test_rim_speed_limit() -> None:
    wheels = WheelsSettings()
    motor = wheels.velocity_limit_rad_s * wheels.radius_m
    assert rim_speed_limit_m_s(ControlSettings(), wheels) == pytest.approx(motor)
    assert rim_speed_limit_m_s(ControlSettings(max_wheel_speed_m_s=0.5), wheels) == 0.5
    assert rim_speed_limit_m_s(ControlSettings(max_wheel_speed_m_s=5.0), wheels) == pytest.approx(motor)


def test_morph_targets() -> None:
    control = ControlSettings()
    assert control.morph_target_m(shape="rover") == (1.12, 1.12)
    assert control.morph_target_m(tendon_m=[0.9, 1]) == (0.9, 1.0)
    for bad in (
        {"shape": "cube"},
        {"tendon_m": [0.9]},
        {"tendon_m": [0.9, math.nan]},
        {"tendon_m": [0.9, True]},
        {"tendon_m": [0.1, 0.9]},
        {"shape": "rover", "tendon_m": [0.9, 0.9]},
        {},
    ):
        with pytest.raises(ControlError):
            control.morph_target_m(**bad)


# --- gain profiles --------------------------------------------------------------------------------------------


def gains_of(pid: VelocityPid) -> tuple[PidGainsSettings, PidGainsSettings]:
    return pid.forward.gains, pid.yaw.gains


def test_the_default_file_ships_the_paper_profile_and_the_tuning_runs_winner() -> None:
    control = config.load(DEFAULT_CONFIG).control
    assert (control.profile, control.profiles.paper, control.profiles.tuned) == ("paper", PAPER_GAINS, TUNED_GAINS)
    assert TUNED_GAINS.forward == PAPER_GAINS.forward
    tune = DEFAULT_CONFIG.parents[1] / "reports" / "tune" / "tune.json"
    winner = json.loads(tune.read_text())["winner"]["gains"]
    assert (TUNED_GAINS.yaw.kp, TUNED_GAINS.yaw.ki, TUNED_GAINS.yaw.kd) == (winner["kp"], winner["ki"], winner["kd"])
    assert gains_of(VelocityPid.from_settings(control)) == (PAPER_GAINS.forward, PAPER_GAINS.yaw)


def test_a_profile_is_chosen_in_the_config_and_the_pid_runs_with_its_gains() -> None:
    control = config.loads(MINIMAL + "control:\n  profile: tuned\n").control
    assert control.gains == TUNED_GAINS
    assert control.gains_sources() == {
        "forward": "profiles.tuned.forward",
        "yaw": "profiles.tuned.yaw",
        "wind_down": "profiles.tuned.wind_down",
    }
    assert gains_of(VelocityPid.from_settings(control)) == (TUNED_GAINS.forward, TUNED_GAINS.yaw)
    # A profile's numbers are the config's to change.
    edited = config.loads(
        MINIMAL + "control:\n  profiles:\n    paper:\n"
        "      forward: {kp: 0.5, ki: 0.0, kd: 0.0, integral_limit: 0.1}\n"
        "      yaw: {kp: 1.5, ki: 0.0, kd: 0.0, integral_limit: 0.1}\n"
        "      wind_down: 0.9\n"
    ).control
    assert (edited.gains.forward.kp, edited.gains.yaw.kp, edited.gains.wind_down) == (0.5, 1.5, 0.9)
    assert edited.profiles.tuned == TUNED_GAINS


def test_a_profile_carries_its_own_wind_down_and_the_pid_runs_with_it() -> None:
    paper = config.loads(MINIMAL).control
    tuned = config.loads(MINIMAL + "control:\n  profile: tuned\n").control
    # The tuned gains were searched with α 0.95; the paper profile's α is calibrated on its yaw result.
    assert (PAPER_GAINS.wind_down, TUNED_GAINS.wind_down) == (0.9975, 0.95)
    for control, alpha in ((paper, PAPER_GAINS.wind_down), (tuned, TUNED_GAINS.wind_down)):
        pid = VelocityPid.from_settings(control)
        assert control.gains.wind_down == pid.forward.wind_down == pid.yaw.wind_down == alpha
    assert paper.gains_sources()["wind_down"] == "profiles.paper.wind_down"
    # control.wind_down replaces the chosen profile's α, as forward / yaw replace its loops.
    override = config.loads(MINIMAL + "control:\n  profile: tuned\n  wind_down: 0.99\n").control
    assert override.gains.wind_down == VelocityPid.from_settings(override).yaw.wind_down == 0.99
    assert override.gains.yaw == TUNED_GAINS.yaw and override.gains_sources()["wind_down"] == "wind_down"
    assert "wind_down 0.99 (control.wind_down)" in override.gains_summary()


def test_a_profile_written_without_its_wind_down_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"control\.profiles\.paper\.wind_down: required value missing"):
        config.loads(
            MINIMAL + "control:\n  profiles:\n    paper:\n"
            "      forward: {kp: 0.5, ki: 0.0, kd: 0.0, integral_limit: 0.1}\n"
            "      yaw: {kp: 1.5, ki: 0.0, kd: 0.0, integral_limit: 0.1}\n"
        )
    with pytest.raises(ConfigError, match=r"control\.wind_down: .*1\.5"):
        config.loads(MINIMAL + "control:\n  wind_down: 1.5\n")


def test_forward_or_yaw_replaces_one_loop_of_the_chosen_profile() -> None:
    control = config.loads(
        MINIMAL + "control:\n  profile: tuned\n  forward: {kp: 0.5, ki: 0.02, kd: 0.0, integral_limit: 0.1}\n"
    ).control
    assert control.gains.forward == PidGainsSettings(kp=0.5, ki=0.02, kd=0.0, integral_limit=0.1)
    assert control.gains.yaw == TUNED_GAINS.yaw
    assert control.gains_sources() == {
        "forward": "forward",
        "yaw": "profiles.tuned.yaw",
        "wind_down": "profiles.tuned.wind_down",
    }
    assert gains_of(VelocityPid.from_settings(control))[0].kp == 0.5
    summary = control.gains_summary()
    assert "profile tuned" in summary and "forward kp 0.5 ki 0.02 kd 0 integral_limit 0.1 (control.forward)" in summary
    assert "yaw kp 5 ki 0.427 kd 0.00101 integral_limit 0.5 (control.profiles.tuned.yaw)" in summary


def test_profile_problems_are_named() -> None:
    assert problems_of("control:\n  profile: stiff\n") == [
        "t.yaml: control.profile: expected one of paper, tuned, found 'stiff'"
    ]
    assert problems_of("control:\n  profiles:\n    fast: {}\n") == [
        "t.yaml: control.profiles.fast: unknown key (expected one of: paper, tuned)"
    ]
    assert problems_of("control:\n  yaw: {kp: 2.0}\n") == [
        "t.yaml: control.yaw.ki: required value missing (expected number)",
        "t.yaml: control.yaw.kd: required value missing (expected number)",
        "t.yaml: control.yaw.integral_limit: required value missing (expected number)",
    ]


def test_check_config_shows_the_gains_in_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from goatd.commands import check_config

    path = tmp_path / "c.yaml"
    path.write_text(MINIMAL + "control:\n  profile: tuned\n  heading_hold: true\n")
    assert check_config.run(argparse.Namespace(file=str(path), json=False)) == 0
    out = capsys.readouterr().out
    assert yaml.safe_load(out)["control"]["profile"] == "tuned"  # still the resolved config, as YAML
    (last,) = out.splitlines()[-1:]
    assert last.startswith("# PID gains in force, profile tuned: ") and last.endswith("; heading hold on")
    assert "yaw kp 5 ki 0.427 kd 0.00101 integral_limit 0.5 (control.profiles.tuned.yaw)" in last


def test_heading_settings_problems() -> None:
    assert problems_of("control:\n  heading_hold: true\n  pid_enabled: false\n") == [
        "t.yaml: control.heading_hold: expected pid_enabled true: heading hold acts through the yaw loop"
    ]
    assert problems_of("control:\n  max_yaw_rad_s: 0.2\n  heading_yaw_threshold_rad_s: 0.2\n") == [
        "t.yaml: control.heading_max_correction_rad_s: expected at most max_yaw_rad_s 0.2, found 0.3",
        "t.yaml: control.heading_yaw_threshold_rad_s: expected < max_yaw_rad_s 0.2, found 0.2",
    ]
    assert problems_of("control:\n  heading_max_error_rad: 0\n") == [
        "t.yaml: control.heading_max_error_rad: expected > 0.0 rad, found 0.0"
    ]


# --- heading hold ---------------------------------------------------------------------------------------------


def hold(
    *,
    gain: float = 2.0,
    max_error: float = 0.3,
    max_correction: float = 0.25,
    threshold: float = 0.02,
    line_gain: float = 0.0,
    max_cross_track: float = 1.0,
) -> HeadingHold:
    return HeadingHold(
        gain_per_s=gain,
        max_error_rad=max_error,
        max_correction_rad_s=max_correction,
        yaw_threshold_rad_s=threshold,
        max_dt_s=5 * T,
        line_gain_rad_m=line_gain,
        max_cross_track_m=max_cross_track,
    )


def test_heading_is_taken_on_the_first_tick_then_integrated_with_each_ticks_dt() -> None:
    h = hold()
    assert h.update(0.3, 0.0, 0.4, T) == HeadingTerms(True, 0.0, 0.0)  # the heading now is the one held
    first = h.update(0.3, 0.0, 0.1, T)
    assert (first.error_rad, first.correction_rad_s) == pytest.approx((0.1 * T, -2.0 * 0.1 * T))
    late = h.update(0.3, 0.0, 0.1, 3 * T)  # a late tick: its whole dt, as the PID's integral
    assert late.error_rad == pytest.approx(0.1 * 4 * T)
    stalled = h.update(0.3, 0.0, 0.1, 40 * T)  # past max_dt_s: at most max_dt_s
    assert stalled.error_rad == pytest.approx(0.1 * 9 * T) and h.late_ticks == 1


def test_a_robot_drifting_left_is_steered_right_and_one_drifting_right_left() -> None:
    left, right = hold(), hold()
    left.update(0.3, 0.0, 0.0, T)
    right.update(0.3, 0.0, 0.0, T)
    for _ in range(5):
        to_left = left.update(0.3, 0.0, 0.2, T)  # counter-clockwise seen from above: a left turn
        to_right = right.update(0.3, 0.0, -0.2, T)
    assert to_left.error_rad > 0.0 and to_left.correction_rad_s < 0.0
    assert to_right.error_rad < 0.0 and to_right.correction_rad_s > 0.0
    # ... and through the mixing: the correction slows the right side (eq. 4), turning the robot right
    mixed_left, mixed_right = mix(0.3, to_left.correction_rad_s, 0.5)
    assert mixed_right < mixed_left
    # driving backwards the heading is the same angle: a left drift is still corrected by a right turn
    backwards = hold()
    backwards.update(-0.3, 0.0, 0.0, T)
    assert backwards.update(-0.3, 0.0, 0.2, T).correction_rad_s < 0.0


def test_error_and_correction_are_clamped() -> None:
    h = hold(gain=2.0, max_error=0.3, max_correction=0.25)
    h.update(0.3, 0.0, 0.0, T)
    for _ in range(100):
        terms = h.update(0.3, 0.0, 1.0, T)
    assert (terms.error_rad, terms.correction_rad_s) == (0.3, -0.25)
    back = h.update(0.3, 0.0, -1.0, T)  # the clamped error unwinds at once: no stored excess
    assert back.error_rad == pytest.approx(0.3 - T)


@given(
    st.lists(
        st.tuples(
            st.floats(-1.0, 1.0),  # forward command
            st.sampled_from([0.0, 0.005, -0.019, 0.02, 0.5, -1.0]),  # yaw command
            st.one_of(st.floats(-10.0, 10.0), st.just(math.nan), st.just(math.inf)),  # estimated yaw rate
            st.floats(1e-4, 2.0),  # dt
        ),
        max_size=60,
    ),
    st.floats(0.0, 20.0),
    st.floats(0.01, 3.0),
    st.floats(0.01, 5.0),
)
def test_heading_hold_bounds_always_hold(
    ticks: list[tuple[float, float, float, float]], gain: float, max_error: float, max_correction: float
) -> None:
    h = hold(gain=gain, max_error=max_error, max_correction=max_correction, threshold=0.02)
    for lin, yaw, est, dt in ticks:
        terms = h.update(lin, yaw, est, dt)
        assert abs(terms.error_rad) <= max_error and abs(terms.correction_rad_s) <= max_correction
        asks = abs(lin) > 1e-9 and abs(yaw) < 0.02 and math.isfinite(est)
        assert terms.engaged == asks == h.engaged
        if not asks:
            assert terms == HEADING_OFF and h.error_rad == 0.0


def drifted(h: HeadingHold) -> HeadingHold:
    h.update(0.3, 0.0, 0.0, T)
    h.update(0.3, 0.0, 0.5, T)
    assert h.error_rad != 0.0
    return h


@pytest.mark.parametrize(
    ("lin", "yaw", "est"),
    [
        (0.3, 0.3, 0.5),  # a yaw command: the operator turns
        (0.3, -0.02, 0.5),  # at the threshold counts as a yaw command
        (0.0, 0.0, 0.5),  # both commands zero
        (0.0, 0.01, 0.5),  # no forward command
        (0.3, 0.0, math.nan),  # no estimate
    ],
)
def test_the_held_heading_is_dropped_and_taken_afresh(lin: float, yaw: float, est: float) -> None:
    h = drifted(hold())
    assert h.update(lin, yaw, est, T) == HEADING_OFF and h.error_rad == 0.0
    assert h.update(0.3, 0.0, 0.5, T) == HeadingTerms(True, 0.0, 0.0)  # afresh: no error carried over


def test_a_small_yaw_command_keeps_the_hold_and_reset_drops_it() -> None:
    h = drifted(hold())
    assert h.update(0.3, 0.015, 0.5, T).error_rad == pytest.approx(2 * 0.5 * T)  # below the threshold
    h.reset()
    assert (h.engaged, h.error_rad) == (False, 0.0)
    exact = drifted(hold(threshold=0.0))  # threshold 0: only an exactly zero yaw command holds
    assert exact.update(0.3, 1e-6, 0.5, T) == HEADING_OFF


def test_heading_hold_refuses_what_it_cannot_act_on() -> None:
    h = hold()
    for bad in ((math.nan, 0.0, 0.0, T), (0.3, math.inf, 0.0, T), (0.3, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, math.nan)):
        with pytest.raises(ControlError):
            h.update(*bad)
    with pytest.raises(ControlError):
        HeadingHold(gain_per_s=1.0, max_error_rad=0.0, max_correction_rad_s=0.3, yaw_threshold_rad_s=0.0, max_dt_s=T)
    disabled = HeadingHold(
        gain_per_s=1.0, max_error_rad=0.5, max_correction_rad_s=0.3, yaw_threshold_rad_s=0.02, max_dt_s=T, enabled=False
    )
    assert disabled.update(0.3, 0.0, 0.5, T) == HEADING_OFF


def test_the_line_term_counts_the_offset_from_the_speed_and_heading_and_steers_against_it() -> None:
    h = hold(gain=1.0, max_error=0.5, max_correction=0.3, line_gain=2.0, max_cross_track=0.2)
    h.update(0.4, 0.0, 0.0, T, est_lin_m_s=0.4)
    turned = h.update(0.4, 0.0, 0.1 / T, T, est_lin_m_s=0.4)  # 0.1 rad to the left in one tick
    assert turned.cross_track_m == pytest.approx(0.4 * math.sin(0.1) * T)
    assert turned.correction_rad_s == pytest.approx(-(0.1 + 2.0 * turned.cross_track_m))
    unknown = h.update(0.4, 0.0, 0.0, T, est_lin_m_s=math.nan)  # no speed estimate: the offset stays put
    assert unknown.cross_track_m == turned.cross_track_m
    for _ in range(200):
        far = h.update(0.4, 0.0, 0.0, T, est_lin_m_s=0.4)
    assert far.cross_track_m == 0.2  # clamped
    assert far.correction_rad_s == -0.3  # and the correction too
    h.reset()
    assert h.update(0.4, 0.0, 0.0, T, est_lin_m_s=0.4).cross_track_m == 0.0


@pytest.mark.parametrize(("line_gain", "bound_m"), [(0.0, None), (1.0, 0.1)])
def test_a_steady_unread_turn_leaves_the_line_with_the_heading_alone_and_not_with_the_line_term(
    line_gain: float, bound_m: float | None
) -> None:
    """A unicycle at 0.4 m/s whose yaw rate is heading hold's correction plus a steady 0.05 rad/s turn that nothing
    else answers (the yaw loop taken as perfect, the estimate as true): the heading alone settles at the angle that
    cancels the turn and drifts off sideways; with the line term the offset settles near 0.05 / (k_h k_y)."""
    h = hold(gain=1.0, max_error=0.5, max_correction=0.3, line_gain=line_gain)
    heading_rad = y_m = 0.0
    yaw_rad_s = 0.0
    offsets = []
    for _ in range(int(40.0 / T)):
        terms = h.update(0.4, 0.0, yaw_rad_s, T, est_lin_m_s=0.4)
        yaw_rad_s = terms.correction_rad_s + 0.05
        heading_rad += yaw_rad_s * T
        y_m += 0.4 * math.sin(heading_rad) * T
        offsets.append(y_m)
    if bound_m is None:
        assert offsets[-1] > 0.6  # the heading is held, the line is not
    else:
        assert max(abs(v) for v in offsets) < bound_m and offsets[-1] == pytest.approx(0.05, abs=0.01)


@pytest.mark.parametrize("line_gain", [0.0, 1.0])
def test_a_crab_the_estimator_reads_is_steered_against_by_the_line_term(line_gain: float) -> None:
    """The rover slides sideways at 0.05 m/s while pointing ahead (a weak front wheel), and the estimate reads it:
    the heading alone is held and the robot slides 2 m off in 40 s; the line term turns it into the slide by the
    crab angle, atan(0.05 / 0.4), and the offset settles where that angle is k_y times it."""
    h = hold(gain=1.0, max_error=0.5, max_correction=0.3, line_gain=line_gain)
    heading_rad = y_m = yaw_rad_s = 0.0
    offsets = []
    for _ in range(int(40.0 / T)):
        terms = h.update(0.4, 0.0, yaw_rad_s, T, est_lin_m_s=0.4, est_side_m_s=-0.05)
        yaw_rad_s = terms.correction_rad_s
        heading_rad += yaw_rad_s * T
        y_m += (0.4 * math.sin(heading_rad) - 0.05 * math.cos(heading_rad)) * T
        offsets.append(y_m)
    if line_gain == 0.0:
        assert offsets[-1] == pytest.approx(-2.0, abs=0.01) and heading_rad == 0.0
    else:
        crab = math.atan(0.05 / 0.4)
        assert heading_rad == pytest.approx(crab, abs=0.005) and offsets[-1] == pytest.approx(-crab, abs=0.01)
        assert min(offsets) > -0.2


def heading_pid(**changes: object) -> VelocityPid:
    return VelocityPid.from_settings(dataclasses.replace(ControlSettings(), heading_hold=True, **changes))


def test_the_correction_shifts_the_yaw_loops_command_and_is_reported_in_the_yaw_correction() -> None:
    assert paper_pid().heading is None  # the paper's controller: no heading hold at all
    pid = heading_pid(heading_gain_per_s=2.0, heading_line_gain_rad_m=0.0)
    assert pid.heading is not None and pid.heading.max_dt_s == pytest.approx(5 * T)
    pid.update(0.3, 0.0, 0.3, 0.0, T)
    out = pid.update(0.3, 0.0, 0.3, 0.1, T)
    c = -2.0 * 0.1 * T
    assert out.heading == HeadingTerms(True, pytest.approx(0.1 * T), pytest.approx(c))
    assert out.yaw.feedforward == pytest.approx(c)  # eq. 3 tracks v̂_φ + c
    assert out.yaw.output == pytest.approx(c + 1.0 * (c - 0.1) + out.yaw.integral + out.yaw.derivative)
    assert out.yaw_correction_rad_s == pytest.approx(out.yaw.output - 0.0)  # û_φ − v̂_φ, heading hold included
    # without heading hold the same ticks give eq. 3's correction alone
    plain = paper_pid()
    plain.update(0.3, 0.0, 0.3, 0.0, T)
    alone = plain.update(0.3, 0.0, 0.3, 0.1, T)
    assert alone.heading == HEADING_OFF and alone.yaw_correction_rad_s == alone.yaw.correction


def test_the_pid_reset_drops_the_held_heading_and_idle_and_feedforward_never_hold() -> None:
    pid = heading_pid()
    pid.update(0.3, 0.0, 0.3, 0.0, T)
    pid.update(0.3, 0.0, 0.3, 0.2, T)
    assert pid.heading is not None and pid.heading.error_rad != 0.0
    pid.reset()  # what the controller calls on a stop, a hold and an estimator reset
    assert (pid.heading.engaged, pid.heading.error_rad) == (False, 0.0)
    pid.update(0.3, 0.0, 0.3, 0.2, T)
    idle = pid.update(0.0, 0.0, 0.0, 0.2, T)
    assert idle.mode == "idle" and idle.heading == HEADING_OFF and not pid.heading.engaged
    off = VelocityPid(pid.forward, pid.yaw, enabled=False, heading=pid.heading)
    off.update(0.3, 0.0, 0.3, 0.2, T)
    out = off.update(0.3, 0.0, 0.3, 0.2, T)
    assert out.mode == "feedforward" and out.heading == HEADING_OFF and out.yaw.output == 0.0
