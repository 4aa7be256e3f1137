"""DAgger's rollouts: the dataset generator driven by an estimator through the daemon's own control path."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import pytest

from bench.sim import play
from bench.sim import scenario as scenarios
from bench.sim.dataset import RunSpec, generate_run
from bench.sim.mix import Mix, MixEntry, load_mix, run_specs, with_estimator
from bench.sim.play import EstimatorDriver
from bench.sim.robot import SimRobot
from bench.sim.scenario import Drive
from drivers.dynamixel.settings import MotorsSettings
from goatd.base.contract import N_INPUTS, N_OUTPUTS, WIDTH_LEFT_POINTS, WIDTH_RIGHT_POINTS
from goatd.base.errors import ConfigError
from goatd.base.formats.robot_log import read_robot_log
from goatd.base.formats.sensors import sensors_arrays
from goatd.control.settings import ControlSettings

pytestmark = pytest.mark.timeout(120)

SHIPPED = Path(__file__).resolve().parent.parent / "policy" / "goat_estimator.pt"


class FixedEstimator:
    """Says the robot moves at (u_x, yaw) with W 0.5 m, whatever it reads; or NaN, when told to."""

    metadata: ClassVar[dict[str, object]] = {
        "contract": {"width_left_points": list(WIDTH_LEFT_POINTS), "width_right_points": list(WIDTH_RIGHT_POINTS)}
    }

    def __init__(self, lin_m_s: float, yaw_rad_s: float) -> None:
        self.outputs = np.zeros(N_OUTPUTS, dtype=np.float32)
        for k in WIDTH_LEFT_POINTS:
            self.outputs[3 * k + 1] = 0.25
        for k in WIDTH_RIGHT_POINTS:
            self.outputs[3 * k + 1] = -0.25
        self.outputs[36], self.outputs[41] = lin_m_s, yaw_rad_s
        self.steps = self.resets = 0

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        assert np.asarray(x).shape == (N_INPUTS,)
        self.steps += 1
        return self.outputs.copy()

    def reset(self) -> None:
        self.resets += 1


def _drive(estimator: FixedEstimator, monkeypatch: pytest.MonkeyPatch, ticks: int = 20) -> list[float]:
    """Right-minus-left wheel command per tick, the circle told to yaw at 0.5 rad/s."""
    monkeypatch.setattr(play, "inputs_from_record", lambda record: np.zeros(N_INPUTS))
    control = ControlSettings()
    driver = EstimatorDriver(SimRobot(), control, 1.0, np.random.default_rng(0), estimator)
    driver.drive(Drive(0.0, 0.5))
    spread = []
    for _ in range(ticks):
        driver.observe({})
        driver.update()
        left, right = driver.wheel_command_m_s
        spread.append(right - left)
    return spread


def test_the_estimate_not_the_truth_closes_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """An estimator that reads the commanded yaw leaves the feed-forward mix alone (ω W = 0.25 m/s between the
    sides); one that reads no yaw makes the PID push the sides further apart, tick after tick."""
    content = _drive(FixedEstimator(0.0, 0.5), monkeypatch)
    blind = _drive(FixedEstimator(0.0, 0.0), monkeypatch)
    assert content[-1] == pytest.approx(0.5 * 0.5, rel=0.02)
    assert blind[-1] > 1.5 * content[-1]
    assert blind[-1] > blind[5]  # the integral keeps winding while the estimate says nothing moves


def test_a_non_finite_estimate_resets_the_hidden_state(monkeypatch: pytest.MonkeyPatch) -> None:
    broken = FixedEstimator(0.0, math.nan)
    spread = _drive(broken, monkeypatch, ticks=5)
    assert broken.resets == 5
    assert all(math.isfinite(s) for s in spread)


@pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped estimator")
def test_a_rollout_run_logs_what_the_estimator_drove_and_names_its_artefact(tmp_path: Path) -> None:
    scenario = dataclasses.replace(scenarios.load("g_yawing_in_place"), duration_s=8.0)
    open_loop = generate_run(RunSpec(scenario, 4, "train"), tmp_path / "open", motors=MotorsSettings())
    rollout = generate_run(RunSpec(scenario, 4, "train", str(SHIPPED)), tmp_path / "rollout", motors=MotorsSettings())
    log = read_robot_log(tmp_path / "rollout" / rollout.robot_log)
    estimator = log.header.meta["rollout_estimator"]
    assert estimator["path"] == str(SHIPPED) and len(estimator["sha256"]) == 64
    driven = sensors_arrays(log.records("sensors"))["wheels.command_m_s"]
    scripted = sensors_arrays(read_robot_log(tmp_path / "open" / open_loop.robot_log).records("sensors"))[
        "wheels.command_m_s"
    ]
    assert np.isfinite(driven).all()
    # Turning from 2 s: the estimator's loop adds its corrections to the open loop's mix.
    assert not np.allclose(driven, scripted[: len(driven)], atol=1e-3)


def test_estimator_given_on_the_command_line_drives_every_rollout_entry() -> None:
    mix = load_mix("rollouts")
    swapped = with_estimator(mix, "/tmp/other.pt")
    assert {e.estimator for e in swapped.train} == {"/tmp/other.pt"}
    plain = Mix(name="plain", train=(MixEntry(scenario="a_static_circle", seeds=(1,)),))
    with pytest.raises(ConfigError, match="no entry of the mix has estimator"):
        with_estimator(plain, "/tmp/other.pt")


def test_a_rollout_without_its_artefact_is_refused_before_anything_runs(tmp_path: Path) -> None:
    missing = str(tmp_path / "none.pt")
    mix = Mix(name="m", train=(MixEntry(scenario="g_yawing_in_place", seeds=(1,), estimator=missing),))
    with pytest.raises(ConfigError, match="no artefact at"):
        run_specs(mix)
    names = [s.name for s in run_specs(load_mix("rollouts"))]
    assert all("_rollout__s" in n for n in names) and len(set(names)) == len(names)
