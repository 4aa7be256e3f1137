"""The evaluation's report: ``eval.md`` for people, ``eval.json`` (schema ``goatd.eval/1``) for tools.

The reports are keyed by role (:data:`ROLES`: the shipped estimator, the same with the daemon's gyro
correction after it, the classical baseline, the ungated ablation). The Markdown holds the targets
(:mod:`policy.evaluation.targets`), a comparison of the roles' headline
figures, the unforeseen faults (:mod:`policy.evaluation.unforeseen`: the belief encoder against the ablation on the
``u_*`` scenarios no training run shows), then one Table I per role in the paper's column order: its scenario
rows, the Mean and Std Dev. rows, and below them the scenarios outside Table I (listed, not in the mean). The JSON
holds the same numbers, every run's scored and full-run metrics besides; a figure that could not be measured is
``null`` there and "–" in the Markdown ("n/a" in the unforeseen faults' ablation columns without an ablation).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

from goatd.base import jsonsafe
from policy.evaluation.metrics import ANGULAR_AXES, LINEAR_AXES, METRICS
from policy.evaluation.scoring import (
    MAX_SPEED_M_S,
    MAX_YAW_RATE_RAD_S,
    SPAN_M,
    STATIC_SCORED_S,
    EstimatorReport,
    scenario_frame_points_mm,
)
from policy.evaluation.targets import TargetCheck, check_targets
from policy.evaluation.unforeseen import FIGURES, PREFIX, TENDON_FAULTS, FaultRow, unforeseen_faults

ROLES: Final = ("estimator", "daemon", "baseline", "ablation")
"""The estimators a report compares: the shipped model, the shipped model as goatd run uses it (gyro-corrected),
the classical baseline, the ungated ablation."""
SCHEMA: Final = "goatd.eval/1"

COLUMN_HEADERS: Final[dict[str, str]] = {
    "frame_points_mm": "Frame Points (mm)",
    "gravity_deg": "Gravity (°)",
    "u_x_mm_s": "u_x (mm/s)",
    "u_y_mm_s": "u_y (mm/s)",
    "u_z_mm_s": "u_z (mm/s)",
    "linear_mean_mm_s": "Lin. Mean (mm/s)",
    "roll_rate_deg_s": "u_ψ roll (°/s)",
    "pitch_rate_deg_s": "u_θ pitch (°/s)",
    "yaw_rate_deg_s": "u_φ yaw (°/s)",
    "angular_mean_deg_s": "Ang. Mean (°/s)",
    "width_mm": "W (mm)",
}
"""The Table I column of each metric."""
_DECIMALS: Final[dict[str, int]] = {
    "frame_points_mm": 1,
    "gravity_deg": 2,
    "linear_mean_mm_s": 1,
    "angular_mean_deg_s": 2,
    "width_mm": 1,
    **dict.fromkeys(LINEAR_AXES, 1),
    **dict.fromkeys(ANGULAR_AXES, 2),
}
COMPARISON_ROWS: Final[tuple[tuple[str, str, int], ...]] = (
    ("frame points (mm)", "frame_points_mm", 1),
    ("frame points (% of span)", "frame_points_pct_span", 1),
    ("linear velocity u_x, dynamic (mm/s)", "linear_velocity_mm_s", 1),
    ("linear velocity (% of 0.4 m/s)", "linear_velocity_pct_max", 1),
    ("yaw rate (rad/s)", "yaw_rate_rad_s", 3),
    ("yaw rate (% of 1 rad/s)", "yaw_rate_pct_max", 1),
    ("gravity (°)", "gravity_deg", 2),
    ("width W (mm)", "width_mm", 1),
)
"""The headline figures of the comparison table: title, key, decimals."""


def _fmt(value: float, decimals: int = 1) -> str:
    return f"{value:.{decimals}f}" if math.isfinite(value) else "–"


def _row(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |"


# --- Markdown -----------------------------------------------------------------------------------------------


def table_markdown(report: EstimatorReport) -> str:
    """One estimator's Table I: scenario rows, Mean, Std Dev., then the scenarios outside Table I."""
    head = ["Scenario", *(COLUMN_HEADERS[k] for k in METRICS), "rows"]
    lines = [_row(head), _row(["---", *("---:" for _ in METRICS), "---:"])]

    def metric_cells(values: Mapping[str, float]) -> list[str]:
        return [_fmt(values[k], _DECIMALS[k]) for k in METRICS]

    for s in report.table_rows:
        lines.append(_row([s.group, *metric_cells(s.metrics()), str(s.errors.rows)]))
    mean, std = report.summary()
    lines.append(_row(["**Mean**", *metric_cells(mean), ""]))
    lines.append(_row(["**Std Dev.**", *metric_cells(std), ""]))
    if report.other_rows:
        lines.append(_row(["*not in Table I, not in the mean:*", *("" for _ in METRICS), ""]))
        for s in report.other_rows:
            lines.append(_row([f"*{s.group}*", *metric_cells(s.metrics()), str(s.errors.rows)]))
    return "\n".join(lines)


def headline_markdown(report: EstimatorReport) -> str:
    h = report.headline()
    return (
        f"Headline: frame points {_fmt(h['frame_points_mm'])} mm ({_fmt(h['frame_points_pct_span'])} % of the "
        f"{SPAN_M:g} m span); linear velocity {_fmt(h['linear_velocity_mm_s'])} mm/s "
        f"({_fmt(h['linear_velocity_pct_max'])} % of {MAX_SPEED_M_S:g} m/s; u_x over the dynamic rows); yaw rate "
        f"{_fmt(h['yaw_rate_rad_s'], 3)} rad/s ({_fmt(h['yaw_rate_pct_max'])} % of {MAX_YAW_RATE_RAD_S:g} rad/s); "
        f"gravity {_fmt(h['gravity_deg'], 2)}°; width W {_fmt(h['width_mm'])} mm."
    )


def comparison(reports: Mapping[str, EstimatorReport]) -> dict[str, dict[str, float]]:
    """Per role: the headline figures, scenario A's and E's frame-point RMSE and their ratio."""
    out: dict[str, dict[str, float]] = {}
    for role, report in reports.items():
        values = dict(report.headline())
        values["a_frame_points_mm"] = scenario_frame_points_mm(report, "(A)")
        values["e_frame_points_mm"] = scenario_frame_points_mm(report, "(E)")
        values["e_over_a"] = values["e_frame_points_mm"] / values["a_frame_points_mm"]
        out[role] = values
    return out


def comparison_markdown(reports: Mapping[str, EstimatorReport]) -> str:
    values = comparison(reports)
    roles = list(reports)
    lines = [
        _row(["", *(f"{role}: {reports[role].name}" for role in roles)]),
        _row(["---", *("---:" for _ in roles)]),
    ]
    rows = (
        *COMPARISON_ROWS,
        ("(A) frame points (mm)", "a_frame_points_mm", 1),
        ("(E) frame points (mm)", "e_frame_points_mm", 1),
        ("(E) / (A)", "e_over_a", 2),
    )
    for title, key, decimals in rows:
        lines.append(_row([title, *(_fmt(values[role][key], decimals) for role in roles)]))
    return "\n".join(lines)


def targets_markdown(checks: Sequence[TargetCheck]) -> str:
    lines = [_row(["target", "value", "limit", "result"]), _row(["---", "---:", "---:", "---"])]
    for c in checks:
        verdict = "n/a" if c.passed is None else ("**pass**" if c.passed else "**MISS**")
        decimals = 3 if c.unit == "rad/s" else 2 if c.unit in ("°", "×") else 1
        lines.append(
            _row(
                [
                    c.name,
                    f"{_fmt(c.value, decimals)} {c.unit}",
                    f"{_fmt(c.limit, decimals)} {c.unit}",
                    f"{verdict}: {c.detail}",
                ]
            )
        )
    return "\n".join(lines)


FAULT_COLUMNS: Final[dict[str, tuple[str, int]]] = {
    "frame_points_mm": ("Frame Points (mm)", 1),
    "u_x_mm_s": ("u_x RMSE (mm/s)", 1),
    "yaw_rate_rad_s": ("yaw rate RMSE (rad/s)", 3),
}
"""The unforeseen-fault table's figures: header and decimals (each once per role)."""


def unforeseen_markdown(estimator: EstimatorReport, ablation: EstimatorReport | None) -> str:
    """The unforeseen faults: a row per ``u_*`` scenario, the tendon-fault mean; "n/a" for a missing ablation."""
    faults = unforeseen_faults(estimator, ablation)
    if not faults.rows:
        return f"No unforeseen-fault scenario ({PREFIX}*) in this split."
    head = ["Scenario", "runs"]
    for key in FIGURES:
        title = FAULT_COLUMNS[key][0]
        head += [f"{title}: belief encoder", f"{title}: ablation"]
        if key == "frame_points_mm":
            head.append("ablation / belief encoder")
    lines = [_row(head), _row(["---", *("---:" for _ in head[1:])])]

    def cells(row: FaultRow) -> list[str]:
        out = [str(row.runs)]
        for key in FIGURES:
            decimals = FAULT_COLUMNS[key][1]
            out.append(_fmt(row.estimator[key], decimals))
            out.append("n/a" if row.ablation is None else _fmt(row.ablation[key], decimals))
            if key == "frame_points_mm":
                out.append("n/a" if row.ablation is None else _fmt(row.ablation_over_estimator, 2))
        return out

    for row in faults.rows:
        lines.append(_row([row.scenario, *cells(row)]))
    if faults.tendon_mean is not None:
        present = faults.tendon_present
        title = f"**mean, tendon faults ({len(present)} of {len(TENDON_FAULTS)})**"
        lines.append(_row([title, *cells(faults.tendon_mean)]))
    intro = (
        "Scenarios whose faults no training run shows, each pooled over its seeds and scored like a Table I row "
        f"(static runs on their last {STATIC_SCORED_S:.0f} s). Above 1, ablation / belief encoder says the gate on "
        "the tendon lengths helps."
    )
    if faults.tendon_mean is not None:
        intro += (
            f" The tendon-fault mean is over {', '.join(faults.tendon_present)}; its ratio is that of the two mean "
            "frame-point errors."
        )
    return intro + "\n\n" + "\n".join(lines)


def markdown(
    reports: Mapping[str, EstimatorReport],
    *,
    title: str = "GOAT state estimator: evaluation (paper Table I layout)",
    dataset: str = "",
    plots: Sequence[str] = (),
    notes: Sequence[str] = (),
) -> str:
    """The whole report: targets, comparison, then one Table I per estimator (``reports`` keyed by role)."""
    parts = [f"# {title}", ""]
    first = next(iter(reports.values()))
    n_rows = sum(int(r.mask.sum()) for r in first.runs)
    if dataset:
        parts += [
            f"Data: {dataset}; {len(first.runs)} run(s), {n_rows} scored rows at 20 Hz; static runs scored on "
            f"their last {STATIC_SCORED_S:.0f} s (the paper: 5 s of each held shape), full-run figures in eval.json.",
            "",
        ]
    estimator = reports.get("estimator")
    if estimator is not None:
        parts += [
            "## Targets",
            "",
            targets_markdown(check_targets(estimator, reports.get("baseline"), reports.get("ablation"))),
            "",
        ]
    parts += ["## Comparison", "", comparison_markdown(reports), ""]
    if estimator is not None:
        unforeseen = unforeseen_markdown(estimator, reports.get("ablation"))
        parts += ["## Unforeseen faults (never in training)", "", unforeseen, ""]
    for role, report in reports.items():
        source = f" ({report.source})" if report.source else ""
        parts += [f"## {role}: {report.name}{source}", "", table_markdown(report), "", headline_markdown(report), ""]
    if plots:
        parts += ["## Plots", "", *(f"![{Path(p).stem}]({Path(p).name})" for p in plots), ""]
    if notes:
        parts += ["## Notes", "", *(f"* {n}" for n in notes), ""]
    return "\n".join(parts)


# --- JSON ---------------------------------------------------------------------------------------------------


def report_dict(report: EstimatorReport) -> dict[str, Any]:
    """One estimator's scores as plain data: its scenario rows, summary, headline and runs."""
    mean, std = report.summary()
    return {
        "name": report.name,
        "source": report.source,
        "scenarios": [
            {
                "scenario": s.group,
                "scenario_names": list(s.scenarios),
                "kind": s.kind,
                "in_table_i": s.in_table,
                "runs": list(s.runs),
                "rows": s.errors.rows,
                "metrics": s.metrics(),
            }
            for s in report.scenarios
        ],
        "mean": mean,
        "std": std,
        "headline": report.headline(),
        "runs": [
            {
                "name": r.name,
                "scenario": r.group,
                "rows": int(r.mask.shape[0]),
                "scored_rows": r.errors.rows,
                "metrics": r.metrics(),
                "full_run": r.full_run_metrics(),
            }
            for r in report.runs
        ],
    }


def to_json(reports: Mapping[str, EstimatorReport], *, dataset: str = "", plots: Sequence[str] = ()) -> dict[str, Any]:
    """The ``goatd.eval/1`` document; NaN becomes null (through :mod:`goatd.base.jsonsafe`)."""
    estimator = reports.get("estimator")
    checks = check_targets(estimator, reports.get("baseline"), reports.get("ablation")) if estimator else []
    faults = unforeseen_faults(estimator, reports.get("ablation")).to_dict() if estimator else None
    document: dict[str, Any] = jsonsafe.plain(
        {
            "schema": SCHEMA,
            "dataset": dataset,
            "metrics": list(METRICS),
            "estimators": {role: report_dict(r) for role, r in reports.items()},
            "comparison": comparison(reports),
            "unforeseen_faults": faults,
            "targets": [
                {
                    "name": c.name,
                    "value": c.value,
                    "limit": c.limit,
                    "unit": c.unit,
                    "passed": c.passed,
                    "detail": c.detail,
                }
                for c in checks
            ],
            "plots": [Path(p).name for p in plots],
        }
    )
    return document


def write_reports(
    reports: Mapping[str, EstimatorReport],
    out_dir: str | os.PathLike[str],
    *,
    dataset: str = "",
    plots: Sequence[str] = (),
    notes: Sequence[str] = (),
) -> tuple[Path, Path, str]:
    """Write ``eval.md`` and ``eval.json`` into ``out_dir``; returns their paths and the Markdown."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(reports, dataset=dataset, plots=plots, notes=notes)
    md_path, json_path = out / "eval.md", out / "eval.json"
    md_path.write_text(text, encoding="utf-8")
    json_path.write_text(
        json.dumps(to_json(reports, dataset=dataset, plots=plots), indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )
    return md_path, json_path, text
