"""What the estimator's figures must reach, and whether a scored split reaches them.

The first limits are the paper's Table I accuracy, read relative to the robot's scale (see the headline figures of
:mod:`policy.evaluation.scoring`); the last two are the robustness the belief encoder must show beyond it:

* frame points at most 42 mm (4.2 % of the 1 m span);
* linear velocity (u_x over the dynamic rows) at most 25 mm/s (6.3 % of 0.4 m/s);
* yaw rate at most 0.024 rad/s (1.4 °/s);
* gravity at most 1.5°;
* scenario E (the tendon off) at most twice scenario A's frame-point error, and better than both the classical
  baseline's and the ungated ablation's on E (the detached tendon is where the belief encoder's gate should help);
* on the unforeseen tendon faults (:mod:`policy.evaluation.unforeseen`, never in training), the ungated ablation's
  mean frame-point error at least twice the belief encoder's;
* the nominal rolling sphere (``rolling_slope_sphere``) at most 20 mm on frame points.

Each check says pass or miss and by how much, or "not measured" where the split lacks what it needs (no
scenario E, no baseline or ablation given, no tendon fault or rolling sphere in the split), so that a report
never claims a target it could not test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from policy.evaluation.scoring import EstimatorReport, scenario_frame_points_mm
from policy.evaluation.unforeseen import (
    ROLLING_SPHERE,
    TENDON_FAULTS,
    find_row,
    scenario_figures,
    unforeseen_faults,
)

TARGET_FRAME_POINTS_MM: Final = 42.0
TARGET_LINEAR_VELOCITY_MM_S: Final = 25.0
TARGET_YAW_RATE_RAD_S: Final = 0.024
TARGET_GRAVITY_DEG: Final = 1.5
TARGET_E_OVER_A: Final = 2.0
TARGET_TENDON_FAULT_RATIO: Final = 2.0
"""Ablation / belief encoder frame points on the unforeseen tendon faults, at least."""
TARGET_ROLLING_SPHERE_MM: Final = 20.0


@dataclass(frozen=True, slots=True)
class TargetCheck:
    name: str
    value: float
    limit: float
    unit: str
    passed: bool | None
    """None where the split lacks what the target needs."""
    detail: str


def _check(
    name: str,
    value: float,
    limit: float,
    unit: str,
    what: str = "",
    *,
    strict: bool = False,
    at_least: bool = False,
    note: str = "",
) -> TargetCheck:
    """``value`` at most ``limit`` (at least, with ``at_least``; strictly so with ``strict``); ``note`` ends the
    detail whatever the verdict."""
    if not math.isfinite(value) or not math.isfinite(limit):
        return TargetCheck(name, value, limit, unit, None, f"not measured{what}{note}")
    margin = value - limit
    relative = f" ({abs(margin) / limit * 100.0:.0f} %)" if limit else ""
    better = value > limit if at_least else value < limit
    if better or (value == limit and not strict):
        return TargetCheck(name, value, limit, unit, True, f"meets it by {abs(margin):.3g} {unit}{relative}{note}")
    return TargetCheck(name, value, limit, unit, False, f"misses by {abs(margin):.3g} {unit}{relative}{note}")


def _tendon_fault_check(estimator: EstimatorReport, ablation: EstimatorReport | None) -> TargetCheck:
    faults = unforeseen_faults(estimator, ablation)
    present = faults.tendon_present
    missing = [n for n in TENDON_FAULTS if n not in present]
    if not present:
        what, note = " (no tendon fault in the split)", ""
    else:
        what = " (no ablation given)" if ablation is None else ""
        note = f"; mean over {', '.join(present)}" + (f" ({', '.join(missing)} not in the split)" if missing else "")
    return _check(
        "tendon faults: ablation / belief encoder frame points ≥ 2",
        faults.tendon_ratio,
        TARGET_TENDON_FAULT_RATIO,
        "×",
        what,
        at_least=True,
        note=note,
    )


def check_targets(
    estimator: EstimatorReport, baseline: EstimatorReport | None = None, ablation: EstimatorReport | None = None
) -> list[TargetCheck]:
    """Every target of the module's docstring, each with pass/miss and the margin."""
    h = estimator.headline()
    e, a = scenario_frame_points_mm(estimator, "(E)"), scenario_frame_points_mm(estimator, "(A)")
    e_missing = " (no scenario E in the split)" if not math.isfinite(e) else ""
    return [
        _check("frame points", h["frame_points_mm"], TARGET_FRAME_POINTS_MM, "mm"),
        _check("linear velocity (u_x, dynamic rows)", h["linear_velocity_mm_s"], TARGET_LINEAR_VELOCITY_MM_S, "mm/s"),
        _check("yaw rate", h["yaw_rate_rad_s"], TARGET_YAW_RATE_RAD_S, "rad/s"),
        _check("gravity", h["gravity_deg"], TARGET_GRAVITY_DEG, "°"),
        _check("E frame points ≤ 2 × A's", e, TARGET_E_OVER_A * a, "mm", e_missing or " (no scenario A)"),
        _check(
            "E frame points < baseline's",
            e,
            scenario_frame_points_mm(baseline, "(E)"),
            "mm",
            e_missing or (" (no baseline)" if baseline is None else ""),
            strict=True,
        ),
        _check(
            "E frame points < ablation's",
            e,
            scenario_frame_points_mm(ablation, "(E)"),
            "mm",
            e_missing or (" (no ablation given)" if ablation is None else ""),
            strict=True,
        ),
        _tendon_fault_check(estimator, ablation),
        _check(
            "rolling sphere frame points ≤ 20 mm",
            scenario_figures(estimator, ROLLING_SPHERE)["frame_points_mm"],
            TARGET_ROLLING_SPHERE_MM,
            "mm",
            f" (no {ROLLING_SPHERE} in the split)" if find_row(estimator, ROLLING_SPHERE) is None else "",
        ),
    ]
