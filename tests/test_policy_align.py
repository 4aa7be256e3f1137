"""Time alignment of a robot log with its Motive take: synthetic signals with a known offset, then simulated runs
checked against the generator's truth (which the pipeline itself never reads)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from bench.sim import scenario as scenarios
from bench.sim.dataset import RunSpec, generate_run
from bench.sim.randomisation import Randomise
from drivers.dynamixel.settings import MotorsSettings
from goatd.base.errors import GoatdError
from goatd.base.formats.motive_csv import read_motive_csv
from goatd.base.formats.robot_log import read_robot_log
from goatd.base.formats.sensors import sensors_arrays
from policy.data.align import AlignmentError, MotionSignals, align, cross_correlate, mocap_start_unix_s
from policy.data.frame import targets_from_take

pytestmark = pytest.mark.timeout(90)

DYNAMIC = ("g_yawing_in_place", 40.0, 1)
STATIC = ("a_static_circle", 15.0, 2)
ROLLING = ("rolling_slope_sphere", 30.0, 2)
"""Randomised as in make data's seed 2: the circle tips into the sphere on a slope. Its yaw rate and speed drop
out once the frame tips and its width lags the tendons: the motion and shape channels peak within 0.1 s of the
truth but no higher than their own side lobes (ratio 1.25), so by default it is never trained on."""
STILL = ("b_static_rover", 15.0, 2)
"""Settled before the take starts and never moved: nothing to correlate (the circle starts from its built pose and
settles on camera, which the alignment can use)."""


def sim_run(
    factory: pytest.TempPathFactory, scenario: str, duration_s: float, seed: int, *, randomise: bool = False
) -> Path:
    """A simulated run in the session's temporary directory (shared with test_policy_build); its path stem."""
    out = factory.getbasetemp() / "policy-sim"
    loaded = dataclasses.replace(scenarios.load(scenario), duration_s=duration_s)
    if randomise:
        loaded = loaded.randomised(Randomise())
    stem = out / "train" / f"{loaded.name}__s{seed}"
    if not stem.with_suffix(".truth.json").exists():
        spec = RunSpec(loaded, seed, "train")
        generate_run(spec, out, motors=MotorsSettings())
    return stem


def _truth(stem: Path) -> float:
    return float(json.loads(stem.with_suffix(".truth.json").read_text())["mocap_clock_minus_robot_clock_s"])


def _inputs(stem: Path) -> tuple[dict[str, np.ndarray], object, float]:
    log = read_robot_log(stem.with_suffix(".robot.jsonl.gz"))
    take = read_motive_csv(stem.with_suffix(".mocap.csv"))
    return sensors_arrays(log.records("sensors")), targets_from_take(take), mocap_start_unix_s(take, log.header)


# --- synthetic ------------------------------------------------------------------------------------------------


def _smooth_motion(rng: np.random.Generator, times: np.ndarray) -> np.ndarray:
    """Piecewise-constant rates with 0.3 s ramps: what a teleoperated robot's yaw rate and speed look like."""
    knots = np.arange(times[0], times[-1] + 4.0, 2.0)
    levels = rng.uniform(-1.0, 1.0, (knots.shape[0], 2))
    steps = np.stack([np.interp(times, knots + 0.15 * s, levels[:, c], period=None) for c, s in ((0, 1), (1, -1))])
    return steps.T


def test_a_known_offset_is_found_to_a_fraction_of_the_grid_step() -> None:
    rng = np.random.default_rng(7)
    offset = 3.2173
    robot_t = 1_780_000_000.0 + np.arange(0.0, 60.0, 0.05)  # 20 Hz, robot clock
    take_t = np.arange(-2.0, 63.0, 1.0 / 120.0)  # 120 Hz, starts earlier and ends later, on the robot's axis
    truth_t = np.arange(-3.0, 65.0, 0.001)
    motion = _smooth_motion(rng, truth_t)

    def at(t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, truth_t, motion[:, c]) for c in range(2)], axis=1)

    robot = MotionSignals(robot_t, at(robot_t - robot_t[0]) + rng.normal(0, 0.02, (robot_t.shape[0], 2)))
    mocap_values = 0.7 * at(take_t) + 0.1 + rng.normal(0, 0.01, (take_t.shape[0], 2))  # other gain and bias
    mocap_values[1000:1100] = np.nan  # an occlusion
    mocap = MotionSignals(take_t + robot_t[0] + offset, mocap_values)
    found = cross_correlate(robot, mocap, center_s=0.0, window_s=30.0)
    assert found.offset_s == pytest.approx(offset, abs=0.002)
    assert found.peak > 0.95 and found.peak_ratio > 1.5
    assert found.overlap_s == pytest.approx(60.0 - 100 / 120.0, abs=0.1)  # the whole log, less the occlusion


def test_noise_alone_has_no_distinct_peak() -> None:
    rng = np.random.default_rng(3)
    robot_t = np.arange(0.0, 30.0, 0.05)
    take_t = np.arange(-1.0, 31.0, 0.01)
    robot = MotionSignals(robot_t, rng.normal(0, 0.01, (robot_t.shape[0], 2)))
    mocap = MotionSignals(take_t, rng.normal(0, 0.01, (take_t.shape[0], 2)))
    found = cross_correlate(robot, mocap, center_s=0.0, window_s=10.0)
    assert found.peak < 0.6 or found.peak_ratio < 1.5


def test_recordings_that_never_overlap_in_the_window_are_an_error() -> None:
    t = np.arange(0.0, 20.0, 0.05)
    signals = MotionSignals(t, np.stack([np.sin(t), np.cos(t)], axis=1))
    with pytest.raises(AlignmentError, match="do not overlap"):
        cross_correlate(signals, MotionSignals(t + 1000.0, signals.values), center_s=0.0, window_s=30.0)
    assert issubclass(AlignmentError, GoatdError)


# --- simulated runs ---------------------------------------------------------------------------------------------


def test_a_yawing_run_is_aligned_within_10_ms(tmp_path_factory: pytest.TempPathFactory) -> None:
    stem = sim_run(tmp_path_factory, *DYNAMIC)
    arrays, targets, start = _inputs(stem)
    result = align(arrays, targets, start)  # type: ignore[arg-type]
    truth = _truth(stem)
    assert result.method == "xcorr" and result.confident
    assert abs(result.offset_s - truth) <= 0.010, result.note
    assert result.correlation > 0.9 and result.peak_ratio > 1.5
    # A prior seconds off, inside the window, changes nothing.
    shifted = align(arrays, targets, start, prior_offset_s=truth + 7.5)  # type: ignore[arg-type]
    assert shifted.offset_s == pytest.approx(result.offset_s, abs=0.001)  # another grid phase: µs apart
    # The take's time of a robot time, and back.
    t = float(arrays["t"][100])
    assert result.take_time_s(t) == pytest.approx(t + result.offset_s - start)


def test_a_rolling_sphere_is_placed_by_its_acceleration(tmp_path_factory: pytest.TempPathFactory) -> None:
    stem = sim_run(tmp_path_factory, *ROLLING, randomise=True)
    arrays, targets, start = _inputs(stem)
    # By default the motion and shape channels decide alone, and they are not confident here.
    assert not align(arrays, targets, start).confident  # type: ignore[arg-type]
    result = align(arrays, targets, start, acceleration_fallback=True)  # type: ignore[arg-type]
    assert result.method == "xcorr" and result.confident, result.note
    assert "acceleration" in result.note
    # The payload follows the frame's jolts a little late: within 0.1 s, not the yawing run's 10 ms.
    assert abs(result.offset_s - _truth(stem)) <= 0.1, result.note


def test_a_still_run_falls_back_to_the_clock_prior_flagged(tmp_path_factory: pytest.TempPathFactory) -> None:
    stem = sim_run(tmp_path_factory, *STILL)
    arrays, targets, start = _inputs(stem)
    result = align(arrays, targets, start, prior_offset_s=0.25)  # type: ignore[arg-type]
    assert result.method == "prior" and not result.confident
    assert result.offset_s == 0.25 and "low confidence" in result.note and "prior" in result.note
    with pytest.raises(AlignmentError, match="low confidence"):
        align(arrays, targets, start, on_low_confidence="raise")  # type: ignore[arg-type]
    manual = align(arrays, targets, start, manual_offset_s=-1.5, on_low_confidence="raise")  # type: ignore[arg-type]
    assert manual.method == "manual" and manual.offset_s == -1.5 and manual.confident
    assert manual.to_dict()["correlation"] is None  # NaN as null: the dict goes into JSON
