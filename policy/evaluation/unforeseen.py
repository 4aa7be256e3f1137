"""The unforeseen faults: held-out scenarios no training run shows, the belief encoder against the ungated ablation.

The held-out split holds scenarios named ``u_*`` (bench/scenarios/u_*.yaml) whose faults no training run shows
(bench/sim/randomisation.py never draws them): three tendon faults (:data:`TENDON_FAULTS`: a tendon detached in the
rover and in the sphere while the winch encoder keeps the old length, a winch encoder stuck through a morph), where
the gate on the tendon lengths is what should let the belief encoder stop trusting a tendon input that lies; and
wheel faults (a weak side, a wheel at 0.5), where the motion is not what the wheels were commanded.

They have no Table I label, so :mod:`policy.evaluation.scoring` scores each as a row of its own (pooled over its
seeds, static runs on their last seconds, like every row). Per scenario and role this module takes that row's
frame-point RMSE (mm), forward-velocity u_x RMSE (mm/s, the metric of the linear-velocity headline) and yaw-rate
RMSE (rad/s), and the ratio ablation / belief encoder on frame points (above 1: the gate helps). The tendon-fault
mean is the mean of each figure over the tendon faults present, and its ratio is the ratio of the two roles' mean
frame-point errors (one scenario with a tiny error cannot dominate it, as it would a mean of ratios). A figure that
is missing anywhere (no ablation, a role without the row) makes the mean NaN rather than a mean of fewer rows.

A scenario is found by its exact name (never by prefix): ``rolling_slope_sphere`` is not
``rolling_slope_sphere_randomised``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from policy.evaluation.scoring import EstimatorReport, ScenarioResult

PREFIX: Final = "u_"
"""The scenario names of the unforeseen faults start with this."""
TENDON_FAULTS: Final[tuple[str, ...]] = ("u_rover_detached", "u_sphere_detached", "u_stuck_encoder_morph")
"""The faults of the tendon-length inputs: the gate's target is measured on their mean."""
ROLLING_SPHERE: Final = "rolling_slope_sphere"
"""The nominal rolling sphere (not its randomised runs): a target of its own."""
FIGURES: Final[tuple[str, ...]] = ("frame_points_mm", "u_x_mm_s", "yaw_rate_rad_s")
"""What a fault row holds per role, in the table's order."""
MEAN_NAME: Final = "mean of the tendon faults"


def find_row(report: EstimatorReport | None, name: str) -> ScenarioResult | None:
    """The row of scenario ``name`` alone (its group, or a row pooling only that scenario); None without one."""
    if report is None:
        return None
    for s in report.scenarios:
        if s.group == name or s.scenarios == (name,):
            return s
    return None


def scenario_figures(report: EstimatorReport | None, name: str) -> dict[str, float]:
    """:data:`FIGURES` of one scenario's row, NaN without the report or the row."""
    s = find_row(report, name)
    if s is None:
        return dict.fromkeys(FIGURES, math.nan)
    m = s.metrics()
    return {
        "frame_points_mm": m["frame_points_mm"],
        "u_x_mm_s": m["u_x_mm_s"],
        "yaw_rate_rad_s": math.radians(m["yaw_rate_deg_s"]),
    }


def ratio(numerator: float, denominator: float) -> float:
    """``numerator / denominator``; NaN where either is not finite or the denominator is not positive."""
    if not (math.isfinite(numerator) and math.isfinite(denominator)) or denominator <= 0.0:
        return math.nan
    return numerator / denominator


@dataclass(frozen=True, slots=True)
class FaultRow:
    """One unforeseen fault (or the tendon-fault mean): each role's figures."""

    scenario: str
    runs: int
    """The estimator's runs in the row (summed over the scenarios of the mean)."""
    estimator: Mapping[str, float]
    ablation: Mapping[str, float] | None
    """None where no ablation was given."""

    @property
    def ablation_over_estimator(self) -> float:
        """Ablation / belief encoder on frame points; NaN without an ablation or a figure."""
        if self.ablation is None:
            return math.nan
        return ratio(self.ablation["frame_points_mm"], self.estimator["frame_points_mm"])

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "runs": self.runs,
            "estimator": dict(self.estimator),
            "ablation": None if self.ablation is None else dict(self.ablation),
            "ablation_over_estimator": self.ablation_over_estimator,
        }


@dataclass(frozen=True, slots=True)
class UnforeseenFaults:
    """The section of the report: a row per ``u_*`` scenario present, and the tendon-fault mean."""

    rows: tuple[FaultRow, ...]
    tendon_mean: FaultRow | None
    """None where no tendon fault is in the split."""
    has_ablation: bool

    @property
    def tendon_present(self) -> tuple[str, ...]:
        """The tendon faults in the split, in :data:`TENDON_FAULTS` order."""
        names = {r.scenario for r in self.rows}
        return tuple(n for n in TENDON_FAULTS if n in names)

    @property
    def tendon_ratio(self) -> float:
        """Ablation / belief encoder on the mean tendon-fault frame points; NaN where not measurable."""
        return math.nan if self.tendon_mean is None else self.tendon_mean.ablation_over_estimator

    def to_dict(self) -> dict[str, Any]:
        return {
            "rows": [r.to_dict() for r in self.rows],
            "tendon_faults_present": list(self.tendon_present),
            "tendon_mean": None if self.tendon_mean is None else self.tendon_mean.to_dict(),
            "has_ablation": self.has_ablation,
        }


def fault_names(report: EstimatorReport) -> tuple[str, ...]:
    """Every ``u_*`` scenario name of the report's rows, sorted."""
    return tuple(sorted({n for s in report.scenarios for n in s.scenarios if n.startswith(PREFIX)}))


def _mean(rows: list[Mapping[str, float]]) -> dict[str, float]:
    # np.mean, not nanmean: a figure missing in one scenario must not give a mean of the others.
    return {k: float(np.mean([r[k] for r in rows])) for k in FIGURES}


def unforeseen_faults(estimator: EstimatorReport, ablation: EstimatorReport | None = None) -> UnforeseenFaults:
    """The section's rows from the estimator's report and, where given, the ablation's on the same split."""
    rows = []
    for name in fault_names(estimator):
        row = find_row(estimator, name)
        rows.append(
            FaultRow(
                scenario=name,
                runs=len(row.runs) if row is not None else 0,
                estimator=scenario_figures(estimator, name),
                ablation=None if ablation is None else scenario_figures(ablation, name),
            )
        )
    tendon = [r for r in rows if r.scenario in TENDON_FAULTS]
    mean = None
    if tendon:
        ablation_mean = None
        if ablation is not None:
            ablation_mean = _mean([r.ablation for r in tendon if r.ablation is not None])
        mean = FaultRow(
            scenario=MEAN_NAME,
            runs=sum(r.runs for r in tendon),
            estimator=_mean([r.estimator for r in tendon]),
            ablation=ablation_mean,
        )
    return UnforeseenFaults(rows=tuple(rows), tendon_mean=mean, has_ablation=ablation is not None)


def embedded_metrics(faults: UnforeseenFaults, role: str) -> dict[str, Any]:
    """What ``goatd eval --embed-metrics`` writes for one role ("estimator" or "ablation") into its artefact.

    The role's frame-point RMSE per fault scenario (mm), the tendon faults present and, where an ablation was
    given, the tendon-fault ratio ablation / belief encoder.
    """
    out: dict[str, Any] = {"tendon_faults_present": list(faults.tendon_present)}
    if role == "ablation":
        out["frame_points_mm"] = {
            r.scenario: r.ablation["frame_points_mm"] for r in faults.rows if r.ablation is not None
        }
    else:
        out["frame_points_mm"] = {r.scenario: r.estimator["frame_points_mm"] for r in faults.rows}
    if faults.has_ablation:
        out["tendon_ablation_over_estimator"] = faults.tendon_ratio
    return out
