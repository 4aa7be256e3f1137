"""The daemon's estimate path (goatd.daemon.estimate): the gyro correction's physics and the path's faults."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from goatd.base.contract import (
    ANGULAR_VELOCITY_SLICE,
    GRAVITY_SLICE,
    N_INPUTS,
    N_OUTPUTS,
)
from goatd.base.contract import IMU_GRAVITY_SLICE as IMU_GRAVITY
from goatd.base.contract import IMU_RATE_SLICE as IMU_RATE
from goatd.control.settings import ControlSettings
from goatd.daemon import config
from goatd.daemon.controller import Controller
from goatd.daemon.estimate import EstimatePath, GyroCorrection, network_stride, vertical_rate_rad_s

PERIOD_S = 0.05
TAU_S = 1.0
YAW = ANGULAR_VELOCITY_SLICE.start + 2


def _rotation_x(angle_rad: float) -> npt.NDArray[np.float64]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _inputs(vertical_rate_rad_s: float, *, tilt_rad: float = 0.0) -> np.ndarray:
    """21 inputs of a payload tilted ``tilt_rad`` about its x axis, turning at ``vertical_rate_rad_s`` about the
    world's vertical."""
    x = np.zeros(N_INPUTS)
    to_sensor = _rotation_x(tilt_rad).T  # world -> sensor
    x[IMU_GRAVITY] = to_sensor @ np.array([0.0, 0.0, -1.0])
    x[IMU_RATE] = to_sensor @ np.array([0.0, 0.0, vertical_rate_rad_s])
    return x


def _outputs(yaw_rad_s: float) -> np.ndarray:
    """45 outputs of a level frame turning at ``yaw_rad_s``, with frame points 0.5 m apart left to right."""
    y = np.zeros(N_OUTPUTS)
    points = y[:36].reshape(12, 3)
    points[[0, 2], 1] = 0.25
    points[[3, 5], 1] = -0.25
    y[YAW] = yaw_rad_s
    y[GRAVITY_SLICE] = (0.0, 0.0, -1.0)
    return y


def test_the_vertical_rate_is_the_rate_about_up_in_any_attitude() -> None:
    tilted = _inputs(0.4, tilt_rad=0.6)
    assert vertical_rate_rad_s(tilted[IMU_GRAVITY], tilted[IMU_RATE]) == pytest.approx(0.4)
    assert vertical_rate_rad_s(2.0 * tilted[IMU_GRAVITY], tilted[IMU_RATE]) == pytest.approx(0.4)  # any norm
    assert math.isnan(vertical_rate_rad_s(np.zeros(3), tilted[IMU_RATE]))


def test_an_unread_drift_is_taken_from_the_gyro_through_two_lags() -> None:
    """The network reads no turning; the payload's gyro (tilted 20 degrees on its cords) shows a drift of 0.056
    rad/s: the corrected estimate follows two first-order lags of time constant τ up to the drift."""
    gyro = GyroCorrection(TAU_S, PERIOD_S, limit_rad_s=0.3)
    yaw = []
    for _ in range(int(12 * TAU_S / PERIOD_S)):
        yaw.append(gyro.apply(_inputs(0.056, tilt_rad=0.35), _outputs(0.0))[YAW])
    at_two_tau = yaw[int(2 * TAU_S / PERIOD_S) - 1]
    assert at_two_tau == pytest.approx(0.056 * (1.0 - 3.0 * math.exp(-2.0)), rel=0.03)
    assert yaw[-1] == pytest.approx(0.056, rel=1e-3)
    assert gyro.value_rad_s == pytest.approx(0.056, rel=1e-3)


def test_the_correction_keeps_the_networks_fast_answer_and_drops_the_payloads_sway() -> None:
    """A yaw step the network reads at once stays a step (the correction only moves slowly), and the payload
    twisting on its cords at 1 Hz, 0.3 rad/s about the vertical, which the frame does not do, barely reaches the
    estimate (two lags of τ 1 s pass 2.5 % of it)."""
    gyro = GyroCorrection(TAU_S, PERIOD_S, limit_rad_s=0.3)
    steps = int(8 * TAU_S / PERIOD_S)
    t = np.arange(steps) * PERIOD_S
    truth = np.where(t >= 4.0, 0.5, 0.0)
    yaw = np.array(
        [
            gyro.apply(_inputs(float(v) + 0.3 * math.cos(2 * math.pi * tk), tilt_rad=0.2), _outputs(float(v)))[YAW]
            for tk, v in zip(t, truth, strict=True)
        ]
    )
    assert np.abs(yaw - truth).max() < 0.02


def test_the_correction_is_bounded_held_on_a_bad_gyro_and_cleared_on_reset() -> None:
    gyro = GyroCorrection(TAU_S, PERIOD_S, limit_rad_s=0.3)
    for _ in range(400):
        gyro.apply(_inputs(2.0), _outputs(0.0))  # a gyro gone wrong
    assert gyro.value_rad_s == pytest.approx(0.3) and gyro.value_rad_s <= 0.3
    bad = _inputs(0.0)
    bad[IMU_RATE] = math.nan
    assert gyro.apply(bad, _outputs(0.0))[YAW] == pytest.approx(0.3)  # held, still applied
    gyro.reset()
    assert gyro.value_rad_s == 0.0
    alpha = 1.0 - math.exp(-PERIOD_S / TAU_S)
    assert gyro.apply(_inputs(0.0), _outputs(0.1))[YAW] == pytest.approx(0.1 - alpha**2 * 0.1)  # one step from 0


@settings(max_examples=50, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_off_the_estimate_is_the_networks_untouched(gyro_rad_s: float, yaw_rad_s: float) -> None:
    gyro = GyroCorrection(0.0, PERIOD_S, limit_rad_s=0.3)
    y = _outputs(yaw_rad_s)
    assert gyro.apply(_inputs(gyro_rad_s), y) is y


class _Network:
    """A stand-in artefact: level, turning at ``yaw_rad_s``; NaN outputs on the steps in ``nonfinite``."""

    def __init__(self, yaw_rad_s: float = 0.0, width_m: float = 0.5) -> None:
        self.metadata: dict[str, object] = {}
        self.yaw_rad_s = yaw_rad_s
        self.width_m = width_m
        self.nonfinite: set[int] = set()
        self.steps = 0
        self.resets = 0

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        del x
        y = _outputs(self.yaw_rad_s)
        y[:36].reshape(12, 3)[:, 1] *= self.width_m / 0.5
        if self.steps in self.nonfinite:
            y[:] = math.nan
        self.steps += 1
        return y.astype(np.float32)

    def reset(self) -> None:
        self.resets += 1


def test_the_path_steps_corrects_measures_and_names_what_went_wrong() -> None:
    network = _Network(yaw_rad_s=0.0)
    network.nonfinite = {3}
    path = EstimatePath(network, ControlSettings())
    for _ in range(3):
        estimate = path.step(_inputs(0.1))
        assert estimate.fault is None and estimate.width.width_m == pytest.approx(0.5)
    assert 0.0 < estimate.yaw_rad_s < 0.1  # on its way to the gyro's 0.1
    assert path.step(_inputs(0.1)).fault == "estimator.nonfinite"
    missing = _inputs(0.1)
    missing[IMU_RATE] = math.nan
    skipped = path.step(missing)
    assert skipped.fault == "estimator.inputs" and skipped.outputs is None and network.steps == 4  # not stepped
    assert math.isnan(skipped.yaw_rad_s) and skipped.width.origin == "last_good"
    network.width_m = 5.0
    assert path.step(_inputs(0.1)).fault == "estimator.width"
    path.reset()
    assert network.resets == 1 and path.gyro.value_rad_s == 0.0


def test_a_stride_steps_the_network_at_its_trained_rate_and_holds_its_outputs_between() -> None:
    network = _Network(yaw_rad_s=0.2)
    path = EstimatePath(network, ControlSettings(rate_hz=200.0), stride=10)
    estimates = [path.step(_inputs(0.2)) for _ in range(25)]
    assert network.steps == 3  # ticks 0, 10 and 20
    assert [e.policy_s > 0.0 for e in estimates] == [k % 10 == 0 for k in range(25)]
    assert all(e.fault is None and e.outputs is not None for e in estimates)
    assert all(e.yaw_rad_s == pytest.approx(0.2, abs=0.01) for e in estimates)  # held, not dropped
    # A due step waits for usable inputs rather than being skipped: the next usable tick steps.
    missing = _inputs(0.2)
    missing[IMU_RATE] = math.nan
    for _ in range(5):
        path.step(_inputs(0.2))
    assert path.step(missing).fault == "estimator.inputs" and network.steps == 3
    path.step(_inputs(0.2))
    assert network.steps == 4
    # A reset starts over: the next tick steps the fresh hidden state.
    path.reset()
    path.step(_inputs(0.2))
    assert network.steps == 5
    with pytest.raises(ValueError, match="stride"):
        EstimatePath(network, ControlSettings(), stride=0)


def test_the_stride_comes_from_the_loops_rate_and_the_artefacts_training_rate() -> None:
    trained_20 = {"contract": {"rate_hz": 20.0}}
    assert [network_stride(rate, trained_20) for rate in (20.0, 100.0, 200.0, 10.0)] == [1, 5, 10, 1]
    assert network_stride(200.0, {"contract": {"rate_hz": 100.0}}) == 2
    assert network_stride(200.0, {}) == 10  # no contract: goatd.base.contract's 20 Hz
    for every_tick, expected in ((True, 1), (False, 10)):
        flag = str(every_tick).lower()
        cfg = config.loads(f"robot: {{id: t}}\ncontrol: {{rate_hz: 200}}\ndaemon: {{estimator_every_tick: {flag}}}\n")
        controller = Controller(cfg, _Network(yaw_rad_s=0.0), initial_tendon_m=(1.0, 1.0))
        assert controller.estimate.stride == expected
