"""The evaluation: metrics with known errors, grouping, the report files, the spline, and `goatd eval` end to end."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import pytest

from bench.sim import scenario as scenarios
from bench.sim.dataset import RunSpec, generate_run
from drivers.dynamixel.settings import MotorsSettings
from goatd import cli
from goatd.base.contract import N_INPUTS, N_OUTPUTS
from policy.data.build import RunData, build_split
from policy.data.frame import ema, width_m
from policy.evaluation.metrics import (
    METRICS,
    ErrorSums,
    EvaluationError,
    frame_point_rmse_mm,
    gravity_angle_deg,
    squared_errors,
)
from policy.evaluation.report import COLUMN_HEADERS, SCHEMA, write_reports
from policy.evaluation.scoring import EstimatorReport, ModelStepper, evaluate, held_inputs, predict
from policy.evaluation.targets import TargetCheck, check_targets
from policy.evaluation.unforeseen import TENDON_FAULTS, embedded_metrics, unforeseen_faults
from policy.plots import PeriodicSpline, rod_curves

if TYPE_CHECKING:
    from policy.model import BeliefEncoder

pytestmark = pytest.mark.timeout(60)


def circle_targets(n: int, radius_m: float = 0.5) -> np.ndarray:
    """(n, 45) still circle: 12 points on a ring, no motion, gravity straight down."""
    y = np.zeros((n, N_OUTPUTS))
    angles = np.radians([45, 90, 135, 225, 270, 315, 0, 60, 120, 180, 240, 300])
    points = np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles), np.zeros(12)], axis=1)
    y[:, 0:36] = points.reshape(-1)
    y[:, 42:45] = [0.0, 0.0, -1.0]
    return y


def rotation_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# --- metrics ------------------------------------------------------------------------------------------------


def test_a_constant_10_mm_point_offset_is_10_mm_rmse() -> None:
    rng = np.random.default_rng(0)
    truth = circle_targets(50)
    directions = rng.normal(size=(50, 12, 3))
    directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
    estimate = truth.copy()
    estimate[:, 0:36] += 0.010 * directions.reshape(50, 36)
    assert frame_point_rmse_mm(estimate, truth) == pytest.approx(10.0, rel=1e-9)
    assert ErrorSums.of(estimate, truth).metrics()["frame_points_mm"] == pytest.approx(10.0, rel=1e-9)


def test_a_2_degree_rotated_gravity_is_2_degrees_whatever_its_length() -> None:
    truth = circle_targets(20)
    estimate = truth.copy()
    estimate[:, 42:45] = 3.0 * (rotation_x(np.radians(2.0)) @ np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(gravity_angle_deg(estimate, truth), 2.0, rtol=1e-9)
    tiny = truth.copy()
    tiny[:, 42:45] = rotation_x(np.radians(1e-4)) @ np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(gravity_angle_deg(tiny, truth), 1e-4, rtol=1e-6)  # no arccos precision loss
    zero = truth.copy()
    zero[:, 42:45] = 0.0
    np.testing.assert_allclose(gravity_angle_deg(zero, truth), 90.0)


def test_velocity_errors_per_axis_and_their_means() -> None:
    truth = circle_targets(10)
    truth[:, 36:42] = np.random.default_rng(1).normal(size=(10, 6))
    estimate = truth.copy()
    estimate[:, 36:39] += [0.010, -0.020, 0.0]
    estimate[:, 39:42] += np.radians([0.0, 3.0, -1.5])
    m = ErrorSums.of(estimate, truth).metrics()
    assert (m["u_x_mm_s"], m["u_y_mm_s"], m["u_z_mm_s"]) == pytest.approx((10.0, 20.0, 0.0))
    assert m["linear_mean_mm_s"] == pytest.approx(10.0)
    assert (m["roll_rate_deg_s"], m["pitch_rate_deg_s"], m["yaw_rate_deg_s"]) == pytest.approx((0.0, 3.0, 1.5))
    assert m["angular_mean_deg_s"] == pytest.approx(1.5)
    assert m["frame_points_mm"] == 0.0 and m["gravity_deg"] == 0.0 and m["width_mm"] == 0.0
    assert list(m) == list(METRICS)


def test_width_is_between_the_left_and_the_right_wheel_points() -> None:
    truth = circle_targets(1, radius_m=0.5)
    # Points 0, 2 at ±45° from the front-left and rear-left (y = +0.354), 3, 5 at the right (y = −0.354).
    assert width_m(truth)[0] == pytest.approx(2 * 0.5 * math.sin(math.radians(45)))
    estimate = truth.copy()
    estimate[0, 1] += 0.02  # point 0 out by 20 mm: the left mean by 10 mm
    assert squared_errors(estimate, truth)["width_mm"][0] == pytest.approx(100.0)


def test_no_rows_give_nan_metrics_and_null_json() -> None:
    m = ErrorSums().metrics()
    assert all(math.isnan(v) for v in m.values())


# --- stepping and grouping ---------------------------------------------------------------------------------


class Recorder:
    """A stepper that returns fixed outputs and remembers what it was fed."""

    def __init__(self, output: np.ndarray) -> None:
        self.output = output
        self.seen: list[np.ndarray] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, x: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(x))
        return self.output


def make_run(
    name: str, n: int, meta: dict[str, object], targets: np.ndarray | None = None, inputs: np.ndarray | None = None
) -> RunData:
    inputs = np.ones((n, N_INPUTS)) if inputs is None else inputs
    y = circle_targets(n) if targets is None else targets
    return RunData(
        name=name,
        split="test",
        times_s=np.arange(n) / 20.0,
        seq=np.arange(n),
        inputs=inputs,
        targets=y,
        input_valid=np.all(np.isfinite(inputs), axis=1),
        target_valid=np.all(np.isfinite(y), axis=1),
        meta=meta,
    )


def test_held_inputs_keep_the_last_valid_value_and_zero_before_any() -> None:
    x = np.array([[np.nan, 1.0], [2.0, np.nan], [np.nan, np.nan], [5.0, 6.0]])
    np.testing.assert_array_equal(held_inputs(x), [[0.0, 1.0], [2.0, 1.0], [2.0, 1.0], [5.0, 6.0]])


def test_every_row_is_stepped_after_a_reset_and_only_masked_rows_are_scored() -> None:
    truth = circle_targets(10)
    truth[3, 5] = np.nan  # a target gap: stepped, not scored
    inputs = np.ones((10, N_INPUTS))
    inputs[5, 2] = np.nan  # an input gap: stepped with the held value, not scored
    run = make_run("r", 10, {"scenario": "a_static_circle", "label": "(A) Static Circle"}, truth, inputs)
    estimate = circle_targets(1)[0]
    estimate[0] += 0.01
    recorder = Recorder(estimate)
    report = evaluate(recorder, [run, run], name="fixed")
    assert recorder.resets == 2 and len(recorder.seen) == 20
    assert np.all(np.isfinite(recorder.seen[5])) and recorder.seen[5][2] == 1.0
    assert report.runs[0].errors.rows == 8
    assert predict(recorder, run).shape == (10, N_OUTPUTS)


def test_a_stepper_with_the_wrong_shape_or_no_runs_is_refused() -> None:
    run = make_run("r", 3, {})
    with pytest.raises(EvaluationError, match="shape"):
        evaluate(Recorder(np.zeros(7)), [run], name="bad")
    with pytest.raises(EvaluationError, match="no runs"):
        evaluate(Recorder(np.zeros(N_OUTPUTS)), [], name="none")


def offset_estimate(offset_m: float) -> np.ndarray:
    y: np.ndarray = circle_targets(1)[0]
    y[0:36] += offset_m / math.sqrt(3.0)  # every point moved by offset_m along (1, 1, 1)
    return y


class PerRun:
    """Offsets the points by a different amount in each run, in order."""

    def __init__(self, offsets_m: list[float]) -> None:
        self.offsets = list(offsets_m)
        self.current = -1

    def reset(self) -> None:
        self.current += 1

    def step(self, x: np.ndarray) -> np.ndarray:
        return offset_estimate(self.offsets[self.current])


def grouped_report() -> EstimatorReport:
    runs = [
        make_run(
            "e1", 10, {"scenario": "e_static_intermediate_detached", "label": "(E) Static Intermediate w/o Tendon"}
        ),
        make_run("a1", 10, {"scenario": "a_static_circle", "label": "(A) Static Circle", "kind": "static"}),
        make_run("a2", 30, {"scenario": "a_static_circle", "label": "(A) Static Circle", "kind": "static"}),
        make_run("m1", 10, {"scenario": "morph_rover_sphere", "kind": "morph"}),
    ]
    return evaluate(PerRun([0.030, 0.010, 0.020, 0.5]), runs, name="per-run")


def test_runs_are_grouped_by_label_and_pooled_over_rows() -> None:
    report = grouped_report()
    assert [s.group for s in report.scenarios] == [
        "(A) Static Circle",
        "(E) Static Intermediate w/o Tendon",
        "morph_rover_sphere",
    ]
    a = report.scenarios[0]
    assert a.runs == ("a1", "a2") and a.errors.rows == 40 and a.in_table
    # Pooled: √((10 · 10² + 30 · 20²) / 40), not the mean of 10 and 20.
    assert a.metrics()["frame_points_mm"] == pytest.approx(math.sqrt((10 * 100 + 30 * 400) / 40))
    assert not report.scenarios[2].in_table
    mean, std = report.summary()
    # Mean and population std over the Table I rows only: the morph row's 500 mm is left out.
    values = [a.metrics()["frame_points_mm"], 30.0]
    assert mean["frame_points_mm"] == pytest.approx(np.mean(values))
    assert std["frame_points_mm"] == pytest.approx(np.std(values))
    assert report.headline()["frame_points_pct_span"] == pytest.approx(mean["frame_points_mm"] / 10.0)


def test_targets_say_pass_or_miss_and_by_how_much() -> None:
    report = grouped_report()
    checks = {c.name: c for c in check_targets(report, baseline=grouped_report(), ablation=None)}
    frame = checks["frame points"]
    assert frame.passed is True and "meets it by" in frame.detail
    ratio = checks["E frame points ≤ 2 × A's"]
    a = report.scenario("(A)")
    assert a is not None
    assert ratio.limit == pytest.approx(2 * a.metrics()["frame_points_mm"])
    assert ratio.passed is True and "meets it by" in ratio.detail  # 30 mm against 2 × 18 mm
    tight = {c.name: c for c in check_targets(report, baseline=None, ablation=None)}
    assert tight["E frame points < baseline's"].passed is None
    equal = checks["E frame points < baseline's"]
    assert equal.passed is False and equal.detail.startswith("misses by 0 mm")  # equal is not better
    assert checks["E frame points < ablation's"].passed is None


def test_markdown_and_json_carry_every_table_i_column(tmp_path: Path) -> None:
    reports = {"estimator": grouped_report(), "baseline": grouped_report()}
    md_path, json_path, text = write_reports(reports, tmp_path / "out", dataset="synthetic")
    assert md_path.read_text(encoding="utf-8") == text
    for header in COLUMN_HEADERS.values():
        assert header in text
    for row in ("**Mean**", "**Std Dev.**", "(A) Static Circle", "*morph_rover_sphere*", "## Targets", "## Comparison"):
        assert row in text
    assert "(E) / (A)" in text and "% of the 1 m span" in text
    document = json.loads(json_path.read_text(encoding="utf-8"))
    assert document["schema"] == SCHEMA
    scenario_a = document["estimators"]["estimator"]["scenarios"][0]
    assert set(scenario_a["metrics"]) == set(METRICS) and scenario_a["in_table_i"] is True
    assert {t["name"] for t in document["targets"]} >= {"frame points", "gravity", "yaw rate"}
    assert document["estimators"]["baseline"]["headline"]["frame_points_mm"] is not None
    assert document["comparison"]["estimator"]["e_over_a"] > 1.0


# --- the spline ---------------------------------------------------------------------------------------------


def test_the_periodic_spline_passes_through_its_points_and_is_c2_at_them() -> None:
    rng = np.random.default_rng(2)
    angles = np.radians([45, 90, 135, 225, 270, 315])
    points = np.stack([np.cos(angles), 0.7 * np.sin(angles), 0.1 * rng.normal(size=6)], axis=1)
    spline = PeriodicSpline.through(points)
    np.testing.assert_allclose(spline(spline.knots[:-1]), points, atol=1e-12)
    eps = 1e-7
    for t in spline.knots:  # the last knot is where the loop closes
        for derivative, tolerance in ((0, 1e-6), (1, 1e-5), (2, 1e-4)):
            before = spline(np.array([t - eps]), derivative)
            after = spline(np.array([t + eps]), derivative)
            np.testing.assert_allclose(before, after, atol=tolerance)
    # The derivatives are the derivatives: compare with finite differences inside an interval.
    t = np.array([0.3 * spline.knots[1] + 0.7 * spline.knots[2]])
    h = 1e-5
    np.testing.assert_allclose(spline(t, 1), (spline(t + h) - spline(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(spline(t, 2), (spline(t + h, 1) - spline(t - h, 1)) / (2 * h), atol=1e-5)


def test_the_spline_through_a_circle_stays_on_it() -> None:
    curves = rod_curves(circle_targets(1)[0, 0:36].reshape(12, 3))
    # Rod B's points are 60° apart; rod A's leave two 90° gaps (at the front and the back), where a cubic sags
    # by a few per cent of the radius.
    for rod, tolerance_m in (("A", 0.03), ("B", 0.005)):
        curve = curves[rod]
        assert curve.shape == (201, 3)
        np.testing.assert_allclose(curve[0], curve[-1], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(curve[:, :2], axis=1), 0.5, atol=tolerance_m)


def test_the_plotted_raw_imu_is_an_ema_of_0_3() -> None:
    np.testing.assert_allclose(ema(np.array([1.0, 0.0, 0.0]), 0.3, zero_phase=False), [1.0, 0.7, 0.49])


# --- end to end ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two short simulated runs, each listed in both splits (a smoke test, not a measurement)."""
    root = tmp_path_factory.mktemp("eval-data")
    entries = []
    for scenario, duration_s in (("a_static_circle", 5.0), ("g_yawing_in_place", 6.0)):
        spec = RunSpec(dataclasses.replace(scenarios.load(scenario), duration_s=duration_s), 1, "train")
        generate_run(spec, root, motors=MotorsSettings())
        stem = f"train/{scenario}__s1"
        for split in ("train", "test"):
            name = f"{scenario}__s1" + ("" if split == "train" else "_test")
            entries.append(
                {"name": name, "split": split, "robot_log": f"{stem}.robot.jsonl.gz", "mocap": f"{stem}.mocap.csv"}
            )
    (root / "manifest.json").write_text(json.dumps({"schema": "goatd.dataset/1", "runs": entries, "sha256": "ab" * 32}))
    return root


def untrained_model(train: list[RunData]) -> BeliefEncoder:
    import torch

    from policy.model import BeliefEncoder

    torch.manual_seed(0)
    model = BeliefEncoder()
    x = np.concatenate([r.inputs[r.mask] for r in train])
    y = np.concatenate([r.targets[r.mask] for r in train])
    model.set_normalisation(x.mean(0), x.std(0), y.mean(0), y.std(0))
    return model


def test_an_untrained_model_and_the_baseline_are_scored_and_plotted(dataset: Path, tmp_path: Path) -> None:
    from policy import baseline, plots

    train, test = build_split(dataset, "train"), build_split(dataset, "test")
    model = untrained_model(train)
    reports = {
        "estimator": evaluate(ModelStepper(model), test, name="untrained"),
        "baseline": evaluate(baseline.fit(train), test, name="baseline"),
    }
    figures = plots.plot_all(reports, tmp_path)
    names = sorted(p.name for p in figures)
    assert names == ["shape_a_static_circle.png", "yaw_g_yawing_in_place.png"]
    assert all(p.stat().st_size > 10_000 for p in figures)
    md_path, json_path, _ = write_reports(reports, tmp_path, plots=[str(p) for p in figures])
    document = json.loads(json_path.read_text(encoding="utf-8"))
    for report in document["estimators"].values():
        for scenario in report["scenarios"]:
            assert all(isinstance(v, float) and math.isfinite(v) for v in scenario["metrics"].values())
    # Fitted and scored on the same still circle, the tendon map is nearly exact: a sanity check of the plumbing.
    assert document["estimators"]["baseline"]["scenarios"][0]["metrics"]["frame_points_mm"] < 10.0
    assert "![shape_a_static_circle](shape_a_static_circle.png)" in md_path.read_text(encoding="utf-8")


def test_goatd_eval_writes_the_report_and_refuses_missing_files(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from policy import export

    model = untrained_model(build_split(dataset, "train"))
    artefact = tmp_path / "model.pt"
    export.export(model, artefact, {})
    out = tmp_path / "report"
    argv = ["eval", "--model", str(artefact), "--ablation", str(artefact), "--data", str(dataset), "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "## Targets" in printed and "ablation: ungated" in printed
    assert {p.name for p in out.iterdir()} >= {"eval.md", "eval.json", "shape_a_static_circle.png"}
    document = json.loads((out / "eval.json").read_text(encoding="utf-8"))
    assert set(document["estimators"]) == {"estimator", "daemon", "baseline", "ablation"}
    # The same artefact as the estimator and the ablation: the same numbers.
    assert document["comparison"]["estimator"] == document["comparison"]["ablation"]
    # The daemon's estimate is the network's with the gyro correction: only the rates can differ.
    daemon, alone = document["comparison"]["daemon"], document["comparison"]["estimator"]
    for figure in ("frame_points_mm", "linear_velocity_mm_s", "gravity_deg", "width_mm"):
        assert daemon[figure] == alone[figure]

    assert cli.main(["eval", "--model", str(tmp_path / "nope.pt"), "--data", str(dataset), "--out", str(out)]) == 1
    assert "nope.pt: no such file" in capsys.readouterr().err
    assert cli.main(["eval", "--model", str(artefact), "--data", str(tmp_path / "none"), "--out", str(out)]) == 1
    assert "no dataset there" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["eval", "--bogus"])
    assert exit_info.value.code == 2


# --- the unforeseen faults ----------------------------------------------------------------------------------

FAULT_META: dict[str, dict[str, object]] = {
    "a_static_circle": {"label": "(A) Static Circle", "kind": "static"},
    "u_rover_detached": {"kind": "static"},
    "u_sphere_detached": {"kind": "static"},
    "u_stuck_encoder_morph": {"kind": "morph"},
    "u_wheel_half": {"kind": "dynamic"},
    "rolling_slope_sphere": {"kind": "dynamic"},
    "rolling_slope_sphere_randomised": {"kind": "dynamic"},
}
"""A made-up held-out split: one Table I row, the faults, the rolling sphere nominal and randomised."""


class Offsets:
    """Per run, in order: the points moved by p m, u_x by v m/s and the yaw rate by w rad/s."""

    def __init__(self, offsets: list[tuple[float, float, float]]) -> None:
        self.offsets = offsets
        self.current = -1

    def reset(self) -> None:
        self.current += 1

    def step(self, x: np.ndarray) -> np.ndarray:
        points_m, u_x_m_s, yaw_rad_s = self.offsets[self.current]
        y = offset_estimate(points_m)
        y[36] += u_x_m_s
        y[41] += yaw_rad_s
        return y


def fault_report(points_mm: dict[str, float], *, u_x_m_s: float = 0.0, yaw_rad_s: float = 0.0) -> EstimatorReport:
    """Each scenario of ``points_mm`` (two seeds of the rover's detached tendon), its points off by that much;
    u_wheel_half's velocities off besides."""
    runs, offsets = [], []
    for scenario, mm in points_mm.items():
        for seed in (301, 302) if scenario == "u_rover_detached" else (301,):
            runs.append(make_run(f"{scenario}__s{seed}", 10, {"scenario": scenario, **FAULT_META[scenario]}))
            moving = scenario == "u_wheel_half"
            offsets.append((mm / 1000.0, u_x_m_s if moving else 0.0, yaw_rad_s if moving else 0.0))
    return evaluate(Offsets(offsets), runs, name="made up")


ENCODER_MM: Final = {
    "a_static_circle": 8.0,
    "u_rover_detached": 10.0,
    "u_sphere_detached": 20.0,
    "u_stuck_encoder_morph": 30.0,
    "u_wheel_half": 5.0,
    "rolling_slope_sphere": 15.0,
    "rolling_slope_sphere_randomised": 50.0,
}
ABLATION_MM: Final = {**ENCODER_MM, "u_rover_detached": 30.0, "u_sphere_detached": 60.0, "u_stuck_encoder_morph": 60.0}
"""Ratios 3, 3 and 2: their mean is 2.67, the ratio of the mean errors 50 / 20 = 2.5."""


def without(points_mm: dict[str, float], *names: str) -> dict[str, float]:
    return {k: v for k, v in points_mm.items() if k not in names}


def test_unforeseen_rows_hold_each_roles_figures_and_the_ratio_of_the_tendon_means() -> None:
    estimator = fault_report(ENCODER_MM, u_x_m_s=0.020, yaw_rad_s=0.05)
    faults = unforeseen_faults(estimator, fault_report(ABLATION_MM))
    rows = {r.scenario: r for r in faults.rows}
    # Only the u_* scenarios: not Table I's (A), not the rolling sphere.
    assert list(rows) == ["u_rover_detached", "u_sphere_detached", "u_stuck_encoder_morph", "u_wheel_half"]
    assert rows["u_rover_detached"].runs == 2
    assert rows["u_rover_detached"].estimator["frame_points_mm"] == pytest.approx(10.0)
    assert rows["u_rover_detached"].ablation_over_estimator == pytest.approx(3.0)
    assert rows["u_stuck_encoder_morph"].ablation_over_estimator == pytest.approx(2.0)
    wheel = rows["u_wheel_half"]
    assert wheel.estimator["u_x_mm_s"] == pytest.approx(20.0) and wheel.estimator["yaw_rate_rad_s"] == pytest.approx(
        0.05
    )
    assert wheel.ablation is not None and wheel.ablation["u_x_mm_s"] == pytest.approx(0.0)
    mean = faults.tendon_mean
    assert mean is not None and mean.runs == 4 and mean.ablation is not None
    assert mean.estimator["frame_points_mm"] == pytest.approx(20.0)  # the wheel's 5 mm is not a tendon fault
    assert mean.ablation["frame_points_mm"] == pytest.approx(50.0)
    assert faults.tendon_ratio == pytest.approx(2.5)  # the ratio of the means, not the mean 2.67 of the ratios
    assert faults.tendon_present == ("u_rover_detached", "u_sphere_detached", "u_stuck_encoder_morph")
    embedded = embedded_metrics(faults, "ablation")
    assert embedded["frame_points_mm"]["u_sphere_detached"] == pytest.approx(60.0)
    assert embedded["tendon_ablation_over_estimator"] == pytest.approx(2.5)

    alone = unforeseen_faults(estimator)
    assert all(r.ablation is None and math.isnan(r.ablation_over_estimator) for r in alone.rows)
    assert math.isnan(alone.tendon_ratio)
    embedded = embedded_metrics(alone, "estimator")
    assert embedded["frame_points_mm"]["u_stuck_encoder_morph"] == pytest.approx(30.0)
    assert "tendon_ablation_over_estimator" not in embedded
    assert unforeseen_faults(fault_report(without(ENCODER_MM, *TENDON_FAULTS))).tendon_mean is None


def test_the_unforeseen_section_in_markdown_and_json(tmp_path: Path) -> None:
    estimator, ablation = fault_report(ENCODER_MM), fault_report(ABLATION_MM)
    _, json_path, text = write_reports({"estimator": estimator, "ablation": ablation}, tmp_path / "with")
    section = text.split("## Unforeseen faults (never in training)")[1].split("\n## ")[0]
    lines = section.splitlines()
    assert "| u_rover_detached | 2 | 10.0 | 30.0 | 3.00 | 0.0 | 0.0 | 0.000 | 0.000 |" in lines
    assert "| **mean, tendon faults (3 of 3)** | 4 | 20.0 | 50.0 | 2.50 | 0.0 | 0.0 | 0.000 | 0.000 |" in lines
    assert "rolling_slope_sphere" not in section and "Static Circle" not in section
    document = json.loads(json_path.read_text(encoding="utf-8"))["unforeseen_faults"]
    assert len(document["rows"]) == 4 and document["tendon_mean"]["ablation_over_estimator"] == pytest.approx(2.5)

    _, json_path, text = write_reports({"estimator": estimator}, tmp_path / "alone")
    assert "| u_rover_detached | 2 | 10.0 | n/a | n/a | 0.0 | n/a | 0.000 | n/a |" in text.splitlines()
    document = json.loads(json_path.read_text(encoding="utf-8"))["unforeseen_faults"]
    assert document["rows"][0]["ablation"] is None and document["tendon_mean"]["ablation_over_estimator"] is None

    _, _, text = write_reports({"estimator": fault_report({"a_static_circle": 8.0})}, tmp_path / "none")
    assert "No unforeseen-fault scenario (u_*) in this split." in text


TENDON_TARGET: Final = "tendon faults: ablation / belief encoder frame points ≥ 2"
ROLLING_TARGET: Final = "rolling sphere frame points ≤ 20 mm"


def fault_checks(estimator_mm: dict[str, float], ablation_mm: dict[str, float] | None) -> dict[str, TargetCheck]:
    ablation = None if ablation_mm is None else fault_report(ablation_mm)
    return {c.name: c for c in check_targets(fault_report(estimator_mm), ablation=ablation)}


def test_the_tendon_fault_target_passes_misses_and_says_which_faults_it_measured() -> None:
    checks = fault_checks(ENCODER_MM, ABLATION_MM)
    tendon = checks[TENDON_TARGET]
    assert tendon.passed is True and tendon.value == pytest.approx(2.5) and tendon.limit == 2.0
    assert "meets it by 0.5 ×" in tendon.detail
    assert "mean over u_rover_detached, u_sphere_detached, u_stuck_encoder_morph" in tendon.detail
    # The existing targets are all still there, in their order, the two new ones last.
    assert list(checks)[:7] == [
        "frame points",
        "linear velocity (u_x, dynamic rows)",
        "yaw rate",
        "gravity",
        "E frame points ≤ 2 × A's",
        "E frame points < baseline's",
        "E frame points < ablation's",
    ]
    assert list(checks)[7:] == [TENDON_TARGET, ROLLING_TARGET]

    weak_gate = {**ENCODER_MM, "u_rover_detached": 20.0, "u_sphere_detached": 30.0, "u_stuck_encoder_morph": 40.0}
    miss = fault_checks(ENCODER_MM, weak_gate)[TENDON_TARGET]  # 30 / 20
    assert miss.passed is False and miss.value == pytest.approx(1.5) and "misses by 0.5 ×" in miss.detail

    two = fault_checks(without(ENCODER_MM, "u_stuck_encoder_morph"), without(ABLATION_MM, "u_stuck_encoder_morph"))
    partial = two[TENDON_TARGET]
    assert partial.value == pytest.approx(90.0 / 30.0) and partial.passed is True
    assert "mean over u_rover_detached, u_sphere_detached (u_stuck_encoder_morph not in the split)" in partial.detail

    # A figure missing in one role (the ablation without one of the faults) is no mean of the others.
    lopsided = fault_checks(ENCODER_MM, without(ABLATION_MM, "u_stuck_encoder_morph"))[TENDON_TARGET]
    assert lopsided.passed is None and math.isnan(lopsided.value)

    no_ablation = fault_checks(ENCODER_MM, None)[TENDON_TARGET]
    assert no_ablation.passed is None and no_ablation.detail.startswith("not measured (no ablation given)")
    assert "u_rover_detached" in no_ablation.detail
    # Wheel faults alone are not tendon faults: nothing to measure, even with an ablation.
    wheels_only = without(ENCODER_MM, *TENDON_FAULTS)
    no_fault = fault_checks(wheels_only, wheels_only)[TENDON_TARGET]
    assert no_fault.passed is None and no_fault.detail == "not measured (no tendon fault in the split)"


def test_the_rolling_sphere_target_reads_the_nominal_run_and_never_the_randomised_one() -> None:
    rolling = fault_checks(ENCODER_MM, None)[ROLLING_TARGET]
    assert rolling.passed is True and rolling.value == pytest.approx(15.0) and rolling.limit == 20.0
    slow = fault_checks({**ENCODER_MM, "rolling_slope_sphere": 25.0}, None)[ROLLING_TARGET]
    assert slow.passed is False and "misses by 5 mm" in slow.detail
    # Only the randomised runs (50 mm): not measured, although their name starts with the nominal one's.
    randomised_only = fault_checks(without(ENCODER_MM, "rolling_slope_sphere"), None)[ROLLING_TARGET]
    assert randomised_only.passed is None and math.isnan(randomised_only.value)
    assert randomised_only.detail == "not measured (no rolling_slope_sphere in the split)"


def seeded_model(train: list[RunData], seed: int) -> BeliefEncoder:
    import torch

    from policy.model import BeliefEncoder

    torch.manual_seed(seed)
    model = BeliefEncoder()
    x = np.concatenate([r.inputs[r.mask] for r in train])
    y = np.concatenate([r.targets[r.mask] for r in train])
    model.set_normalisation(x.mean(0), x.std(0), y.mean(0), y.std(0))
    return model


def test_goatd_eval_embeds_the_unforeseen_figures_in_both_artefacts(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from policy import export
    from policy.data import build

    # The fixture's test runs stand in for two unforeseen faults (the scenario names are all the report reads).
    renamed = {"a_static_circle": "u_rover_detached", "g_yawing_in_place": "u_wheel_half"}
    real_build_split = build.build_split

    def faulty_split(root: Path, split: str, **kwargs: Any) -> list[RunData]:
        runs = real_build_split(root, split, **kwargs)
        if split != "test":
            return runs
        return [
            dataclasses.replace(r, meta={**r.meta, "scenario": renamed[r.meta["scenario"]], "label": ""}) for r in runs
        ]

    monkeypatch.setattr(build, "build_split", faulty_split)
    train = build.build_split(dataset, "train")
    model_path, ablation_path = tmp_path / "model.pt", tmp_path / "ablation.pt"
    export.export(seeded_model(train, 0), model_path, {})
    export.export(seeded_model(train, 1), ablation_path, {})
    out = tmp_path / "report"
    argv = ["eval", "--model", str(model_path), "--ablation", str(ablation_path), "--data", str(dataset)]
    assert cli.main([*argv, "--out", str(out), "--no-plots", "--embed-metrics"]) == 0
    assert "## Unforeseen faults (never in training)" in capsys.readouterr().out
    document = json.loads((out / "eval.json").read_text(encoding="utf-8"))["unforeseen_faults"]
    rows = {r["scenario"]: r for r in document["rows"]}
    assert set(rows) == {"u_rover_detached", "u_wheel_half"}
    ratio = document["tendon_mean"]["ablation_over_estimator"]
    for role, path in (("estimator", model_path), ("ablation", ablation_path)):
        metrics = export.load(path, threads=None).metadata["metrics"]
        assert isinstance(metrics, dict)
        embedded = metrics["evaluation"]["unforeseen_faults"]
        assert embedded["tendon_faults_present"] == ["u_rover_detached"]
        assert embedded["tendon_ablation_over_estimator"] == pytest.approx(ratio)
        for name, row in rows.items():
            assert embedded["frame_points_mm"][name] == pytest.approx(row[role]["frame_points_mm"])
    # Two different untrained networks: the figures written are each artefact's own.
    assert rows["u_rover_detached"]["estimator"] != rows["u_rover_detached"]["ablation"]
    assert ratio == pytest.approx(
        rows["u_rover_detached"]["ablation"]["frame_points_mm"]
        / rows["u_rover_detached"]["estimator"]["frame_points_mm"]
    )
