"""The closed-loop experiments' report (bench/closed_loop.py): per-variant means over the seeds with their spread,
the targets met or missed, the Markdown and the plot.

A report is the dict :func:`bench.closed_loop.main` writes as ``closed_loop.json``: its runs (``yaw``,
``broken_wheel``: one row per variant and seed), the variants and faults it knows, and the experiment's
constants. :func:`summarise` adds the cells and the targets; :func:`markdown` and :func:`plot` read them.

Targets, each judged on the mean over the seeds (heading hold's on every seed):

* yaw tracking, estimated W + PID: |steady-state error| ≤ ``yaw_paper_rad_s`` with the paper's profile (the
  paper's own result), ≤ ``yaw_tuned_rad_s`` with the tuned profile; the mean is of each seed's |error|;
* broken wheel, each fault: closed loop with the paper's profile at least ``distance_ratio`` × the open loop's
  distance before going off course, the ratio taken seed by seed (the same noise seed) and then averaged;
* broken wheel, each fault: closed loop with the paper's profile and heading hold never off course over its
  whole drive, on every seed.

A target whose runs are not in the report (``--quick`` runs a subset) is "not run".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

MET, MISSED, NOT_RUN = "met", "MISSED", "not run"


@dataclass(frozen=True, slots=True)
class Targets:
    yaw_paper_rad_s: float = 0.11
    yaw_tuned_rad_s: float = 0.05
    distance_ratio: float = 3.0


TARGETS = Targets()
YAW_METRICS = (
    "steady_error_rad_s",
    "abs_error_rad_s",
    "true_yaw_rate_rad_s",
    "estimated_yaw_rate_rad_s",
    "width_used_m",
    "estimated_share",
)
WHEEL_METRICS = (
    "along_m",
    "lateral_end_m",
    "max_lateral_m",
    "heading_change_deg",
    "duration_s",
    "driven_s",
    "speed_m_s",
    "estimated_speed_m_s",
    "estimated_share",
)
PAPER_YAW = {"fixed_w": "0.45", "estimated_w": "0.31", "pid_paper": "0.11"}
"""The paper's steady-state yaw errors, rad/s."""


def stats(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean, min and max of the finite values (NaN where there is none), the values themselves, and how many
    were finite."""
    v = np.array([np.nan if x is None else x for x in values], dtype=np.float64)
    finite = v[np.isfinite(v)]
    mean, low, high = (float(f(finite)) if finite.size else math.nan for f in (np.mean, np.min, np.max))
    return {"mean": mean, "min": low, "max": high, "values": v.tolist(), "n": int(finite.size)}


def _rows(runs: Sequence[dict[str, Any]], **match: str) -> list[dict[str, Any]]:
    """The runs whose fields equal ``match``, in seed order."""
    return sorted((r for r in runs if all(r[k] == v for k, v in match.items())), key=lambda r: int(r["seed"]))


def _ratios(wheel: Sequence[dict[str, Any]], fault: str, variant: str) -> list[float]:
    """Seed by seed, ``variant``'s distance over the open loop's (seeds with both runs)."""
    open_loop = {r["seed"]: r["along_m"] for r in _rows(wheel, fault=fault, variant="open_loop")}
    return [
        r["along_m"] / open_loop[r["seed"]] if open_loop[r["seed"]] > 0 else math.inf
        for r in _rows(wheel, fault=fault, variant=variant)
        if r["seed"] in open_loop
    ]


def _target(key: str, what: str, value: dict[str, Any] | None, met: bool | None) -> dict[str, Any]:
    verdict = NOT_RUN if value is None or met is None else (MET if met else MISSED)
    return {"key": key, "what": what, "value": value, "verdict": verdict}


def summarise(report: dict[str, Any]) -> dict[str, Any]:
    """Each variant's cells (stats over the seeds), each fault's distance ratios, and the targets."""
    yaw_runs, wheel_runs = report["yaw"], report["broken_wheel"]
    yaw = []
    for v in report["variants"]["yaw"]:
        rows = _rows(yaw_runs, variant=v["key"])
        if rows:
            cells = {m: stats([r[m] for r in rows]) for m in YAW_METRICS}
            yaw.append({"variant": v["key"], "name": v["name"], "seeds": [r["seed"] for r in rows], "cells": cells})
    wheel = []
    for f in report["faults"]:
        variants = []
        for v in report["variants"]["broken_wheel"]:
            rows = _rows(wheel_runs, fault=f["key"], variant=v["key"])
            if not rows:
                continue
            cells = {m: stats([r[m] for r in rows]) for m in WHEEL_METRICS}
            ratios = _ratios(wheel_runs, f["key"], v["key"]) if v["key"] != "open_loop" else []
            variants.append(
                {
                    "variant": v["key"],
                    "name": v["name"],
                    "seeds": [r["seed"] for r in rows],
                    "cells": cells,
                    "off_course": [bool(r["off_course"]) for r in rows],
                    "ratio": stats(ratios) if ratios else None,
                }
            )
        if variants:
            wheel.append({"fault": f["key"], "what": f["what"], "variants": variants})
    targets = _targets(report, yaw, wheel)
    return {
        "yaw": yaw,
        "broken_wheel": wheel,
        "targets": targets,
        "missed": [t["what"] for t in targets if t["verdict"] == MISSED],
        "not_run": [t["what"] for t in targets if t["verdict"] == NOT_RUN],
        "all_met": all(t["verdict"] == MET for t in targets),
    }


def _targets(report: dict[str, Any], yaw: list[dict[str, Any]], wheel: list[dict[str, Any]]) -> list[dict[str, Any]]:
    targets = []
    for key, profile, limit in (
        ("pid_paper", "paper", TARGETS.yaw_paper_rad_s),
        ("pid_tuned", "tuned", TARGETS.yaw_tuned_rad_s),
    ):
        row = next((r for r in yaw if r["variant"] == key), None)
        error = row["cells"]["abs_error_rad_s"] if row else None
        met = None if error is None or error["n"] == 0 else error["mean"] <= limit
        targets.append(
            _target(f"yaw_{profile}", f"yaw tracking, {profile} profile: |error| ≤ {limit:g} rad/s", error, met)
        )
    for f in report["faults"]:
        variants = {v["variant"]: v for w in wheel if w["fault"] == f["key"] for v in w["variants"]}
        ratio = variants["pid_paper"]["ratio"] if "pid_paper" in variants else None
        met = None if ratio is None or ratio["n"] == 0 else ratio["mean"] >= TARGETS.distance_ratio
        what = f"{f['what']}: closed loop (paper profile) ≥ {TARGETS.distance_ratio:g}× the open-loop distance"
        targets.append(_target(f"ratio_{f['key']}", what, ratio, met))
        hold = variants.get("heading_hold")
        off = stats([float(o) for o in hold["off_course"]]) if hold else None
        what = f"{f['what']}: heading hold never off course in {report['durations']['wheel_s']:g} s (every seed)"
        targets.append(
            _target(f"heading_hold_{f['key']}", what, off, None if hold is None else not any(hold["off_course"]))
        )
    return targets


# --- Markdown -----------------------------------------------------------------------------------------------------


def cell(stat: dict[str, Any] | None, digits: int = 3, scale: float = 1.0) -> str:
    """``mean (min–max)``, the spread where more than one seed gave a value; — where none did."""
    if stat is None or stat["mean"] is None or not math.isfinite(stat["mean"]):
        return "—"
    text = f"{stat['mean'] * scale:.{digits}f}"
    if stat["n"] > 1:
        text += f" ({stat['min'] * scale:.{digits}f}–{stat['max'] * scale:.{digits}f})"
    return text


def _target_value(t: dict[str, Any]) -> str:
    if t["value"] is None:
        return "—"
    if t["key"].startswith("heading_hold_"):
        values = t["value"]["values"]
        return f"off course on {int(sum(values))} of {len(values)} seed(s)"
    unit = " rad/s" if t["key"].startswith("yaw_") else "×"
    return cell(t["value"], 3 if unit == " rad/s" else 2) + unit


def markdown(report: dict[str, Any]) -> str:
    s, d = report["summary"], report["durations"]
    seeds = " ".join(map(str, report["seeds"]))
    lines = [
        "# Closed loop on the simulated GOAT (`python -m bench.closed_loop`)",
        "",
        f"`python -m bench.closed_loop --seeds {seeds}{' --quick' if report['quick'] else ''}`: estimator "
        f"`{report['estimator']}`, revision {report['revision']}, {report['wall_s'] / 60:.1f} min wall. A cell is "
        f"the mean over {len(report['seeds'])} seed(s) (the simulator's noise seed), min–max in brackets; the "
        "per-seed values are in `closed_loop.json`.",
    ]
    if report["quick"]:
        lines += ["", "**--quick: one seed, short drives, a subset of the variants. Not a measurement.**"]
    lines += [
        "",
        "## Targets (on the mean; heading hold on every seed)",
        "",
        "| target | value | verdict |",
        "|---|---|---|",
    ]
    lines += [f"| {t['what']} | {_target_value(t)} | {t['verdict']} |" for t in s["targets"]]
    lines.append("")
    lines.append(f"Missed: {'; '.join(s['missed'])}." if s["missed"] else "No target missed.")
    if s["not_run"]:
        lines.append(f"Not run: {'; '.join(s['not_run'])}.")
    lines += [
        "",
        f"## Yaw tracking: circle, {report['yaw_command_rad_s']} rad/s in place, last {d['yaw_scored_s']:g} s of "
        f"{d['yaw_turn_s']:g} s",
        "",
        "| configuration | steady-state error rad/s | true yaw rate rad/s | estimated rad/s | W used m | ticks "
        "estimated % | paper |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in s["yaw"]:
        c = row["cells"]
        lines.append(
            f"| {row['name']} | {cell(c['steady_error_rad_s'])} | {cell(c['true_yaw_rate_rad_s'])} | "
            f"{cell(c['estimated_yaw_rate_rad_s'])} | {cell(c['width_used_m'])} | "
            f"{cell(c['estimated_share'], 0, 100)} | {PAPER_YAW.get(row['variant'], '')} |"
        )
    for fault in s["broken_wheel"]:
        lines += [
            "",
            f"## Broken wheel: rover, {report['forward_m_s']} m/s straight, {fault['what']}, up to {d['wheel_s']:g} s",
            "",
            f"| configuration | along the start heading m | × open loop | off course (> {report['off_course_m']} m) "
            "| after s | lateral drift (largest) m | heading change ° | true speed m/s | estimated m/s |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for row in fault["variants"]:
            c, off = row["cells"], row["off_course"]
            lines.append(
                f"| {row['name']} | {cell(c['along_m'], 2)} | {cell(row['ratio'], 2)} | {sum(off)} of {len(off)} "
                f"| {cell(c['duration_s'], 1)} | {cell(c['max_lateral_m'], 2)} | {cell(c['heading_change_deg'], 1)} "
                f"| {cell(c['speed_m_s'])} | {cell(c['estimated_speed_m_s'])} |"
            )
    lines += [
        "",
        f"A broken-wheel run ends 2 s after the robot went off course (its distance is fixed by then) or after "
        f"{d['wheel_s']:g} s. Plot: `closed_loop.png` (seed {report['seeds'][0]}).",
    ]
    return "\n".join(lines) + "\n"


# --- the plot ---------------------------------------------------------------------------------------------------


def plot(report: dict[str, Any], path: Path) -> None:
    """The first seed: the true yaw rate of each yaw variant, and each fault's paths in the start frame."""
    seed = report["seeds"][0]
    faults = [f for f in report["faults"] if any(r["fault"] == f["key"] for r in report["broken_wheel"])]
    names = {v["key"]: v["name"] for v in report["variants"]["yaw"]}
    wheel_names = {v["key"]: v["name"] for v in report["variants"]["broken_wheel"]}
    fig = Figure(figsize=(5.5 * (1 + len(faults)), 4.2))  # the Agg canvas, without pyplot's global state
    axes = np.atleast_1d(fig.subplots(1, 1 + len(faults)))
    a = axes[0]
    for row in (r for r in report["yaw"] if r["seed"] == seed):
        a.plot(row["trace"]["t_s"], row["trace"]["yaw_rate_rad_s"], label=names[row["variant"]])
    a.axhline(report["yaw_command_rad_s"], color="k", linestyle="--", linewidth=0.8, label="command")
    a.set(xlabel="time from the command, s", ylabel="true yaw rate, rad/s", title="Yaw tracking (circle)")
    a.legend(fontsize=8)
    off = report["off_course_m"]
    for b, fault in zip(axes[1:], faults, strict=True):
        for row in (r for r in report["broken_wheel"] if r["seed"] == seed and r["fault"] == fault["key"]):
            xy = np.asarray(row["path_xy_m"], dtype=np.float64).reshape(-1, 2)
            c, s = math.cos(-row["start_heading_rad"]), math.sin(-row["start_heading_rad"])
            rotated = xy @ np.array([[c, s], [-s, c]])
            b.plot(rotated[:, 0], rotated[:, 1], label=wheel_names[row["variant"]])
        b.axhspan(-off, off, color="0.9", label=f"±{off} m of the start line")
        b.set(xlabel="along the start heading, m", ylabel="left of the start line, m", title=fault["what"])
        b.set_aspect("equal", adjustable="datalim")
        b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
