"""The evaluation's figures (PNG, matplotlib's Agg canvas, no pyplot state).

* :func:`plot_shape`: a static scenario's estimated shape against the truth, top and side views: the 12 frame
  points and one closed cubic spline per rod through its six points (the paper's "twice differentiable cubic
  spline"), averaged over the run's last :data:`SHAPE_WINDOW_S` seconds (the paper's 5 s).
* :func:`plot_morph`: a morphing run's width W and frame-point RMSE through time, estimates against the truth.
* :func:`plot_yaw`: a yawing run's yaw rate: estimates, truth and the raw gyro's z through an EMA with α = 0.3.

The spline is a *periodic* interpolating cubic: each rod is a closed loop, so the ring has no ends and the
curve, its tangent and its curvature all close up. It is parameterised by chord length (the six points are not
evenly spaced in every shape; a uniform parameter makes a loop overshoot between close points). With h_i the
knot spacing and M_i the second derivatives at the knots, C² continuity at every knot (indices mod n) is::

    h_{i−1} M_{i−1} + 2 (h_{i−1} + h_i) M_i + h_i M_{i+1} = 6 ((y_{i+1} − y_i)/h_i − (y_i − y_{i−1})/h_{i−1})

a cyclic tridiagonal system, solved densely (n = 6), and on [t_i, t_{i+1}]::

    S(t) = M_i (t_{i+1} − t)³ / 6h_i + M_{i+1} (t − t_i)³ / 6h_i
           + (y_i / h_i − M_i h_i / 6)(t_{i+1} − t) + (y_{i+1} / h_i − M_{i+1} h_i / 6)(t − t_i)
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from goatd.base.contract import ANGULAR_VELOCITY_SLICE, FRAME_POINTS, RATE_HZ
from policy.data.frame import ema, frame_points, width_m
from policy.evaluation.metrics import point_errors_m
from policy.evaluation.scoring import EstimatorReport, RunResult

FloatArray = npt.NDArray[np.float64]

SHAPE_WINDOW_S: Final = 5.0
RAW_IMU_EMA_ALPHA: Final = 0.3
ROD_POINTS: Final = {"A": tuple(range(6)), "B": tuple(range(6, 12))}
"""Indices into FRAME_POINTS of each rod's points, in their order around the rod."""
STATIC_SCENARIOS: Final = (
    "a_static_circle",
    "b_static_rover",
    "c_static_sphere",
    "d_static_intermediate",
    "e_static_intermediate_detached",
)
MORPH_SCENARIO: Final = "morph_rover_sphere"
YAW_SCENARIO: Final = "g_yawing_in_place"
_STYLES: Final = {
    "estimator": ("tab:blue", "-"),
    "daemon": ("tab:purple", "-."),
    "baseline": ("tab:orange", "--"),
    "ablation": ("tab:green", ":"),
}

assert all(FRAME_POINTS[i].startswith(f"marker_rod_{rod.lower()}_") for rod, ix in ROD_POINTS.items() for i in ix)


# --- the spline ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PeriodicSpline:
    """A closed interpolating cubic spline through n points (any dimension), C² everywhere."""

    knots: FloatArray
    """(n + 1,) parameter at each point, the last one (the period) closing the loop."""
    values: FloatArray
    """(n + 1, D) the points, the first repeated at the end."""
    second: FloatArray
    """(n + 1, D) second derivatives at the knots."""

    @classmethod
    def through(cls, points: npt.ArrayLike, knots: npt.ArrayLike | None = None) -> PeriodicSpline:
        """The spline through (n, D) ``points`` (n ≥ 3) in order, closing back to the first; ``knots`` (n + 1,)
        increasing, chord length by default."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p[:, None]
        n = p.shape[0]
        if n < 3:
            raise ValueError(f"a closed spline needs at least 3 points, got {n}")
        closed = np.vstack([p, p[:1]])
        if knots is None:
            chords = np.linalg.norm(np.diff(closed, axis=0), axis=1)
            # Coincident points would give a zero interval; they get a tiny one instead.
            chords = np.maximum(chords, 1e-9 * max(float(chords.max()), 1.0))
            t = np.concatenate([[0.0], np.cumsum(chords)])
        else:
            t = np.asarray(knots, dtype=np.float64)
            if t.shape != (n + 1,) or not np.all(np.diff(t) > 0.0):
                raise ValueError(f"knots must be {n + 1} increasing values")
        h = np.diff(t)
        a = np.zeros((n, n))
        slope = np.diff(closed, axis=0) / h[:, None]
        rhs = np.empty_like(p)
        for i in range(n):
            before = (i - 1) % n
            a[i, before] += h[before]
            a[i, i] += 2.0 * (h[before] + h[i])
            a[i, (i + 1) % n] += h[i]
            rhs[i] = 6.0 * (slope[i] - slope[before])
        m = np.linalg.solve(a, rhs)
        return cls(t, closed, np.vstack([m, m[:1]]))

    @property
    def period(self) -> float:
        return float(self.knots[-1] - self.knots[0])

    def __call__(self, t: npt.ArrayLike, derivative: int = 0) -> FloatArray:
        """(len(t), D) values (or first/second derivatives) at parameters ``t``, wrapped into one period."""
        s = self.knots[0] + np.mod(np.asarray(t, dtype=np.float64) - self.knots[0], self.period)
        i = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, self.knots.shape[0] - 2)
        t0, t1 = self.knots[i][:, None], self.knots[i + 1][:, None]
        h = t1 - t0
        y0, y1 = self.values[i], self.values[i + 1]
        m0, m1 = self.second[i], self.second[i + 1]
        a, b = t1 - s[:, None], s[:, None] - t0
        if derivative == 0:
            out = m0 * a**3 / (6 * h) + m1 * b**3 / (6 * h) + (y0 / h - m0 * h / 6) * a + (y1 / h - m1 * h / 6) * b
        elif derivative == 1:
            out = -m0 * a**2 / (2 * h) + m1 * b**2 / (2 * h) - (y0 / h - m0 * h / 6) + (y1 / h - m1 * h / 6)
        elif derivative == 2:
            out = m0 * a / h + m1 * b / h
        else:
            raise ValueError("derivative must be 0, 1 or 2")
        return np.asarray(out, dtype=np.float64)

    def sample(self, count: int = 200) -> FloatArray:
        """(count + 1, D) points along the whole closed curve, the first repeated at the end."""
        return self(np.linspace(self.knots[0], self.knots[-1], count + 1))


def rod_curves(points: npt.ArrayLike, count: int = 200) -> dict[str, FloatArray]:
    """Per rod, (count + 1, 3) points of its closed spline through its six frame points ((12, 3) in)."""
    p = np.asarray(points, dtype=np.float64)
    return {rod: PeriodicSpline.through(p[list(ix)]).sample(count) for rod, ix in ROD_POINTS.items()}


# --- figures ------------------------------------------------------------------------------------------------


def _find(report: EstimatorReport, scenario: str) -> RunResult | None:
    # The first test run of that scenario (one seed per scenario in the default mix).
    return next((r for r in report.runs if r.scenario == scenario), None)


def _window(run: RunResult, seconds: float) -> npt.NDArray[np.bool_]:
    scored = np.flatnonzero(run.mask)
    window = np.zeros_like(run.mask)
    window[scored[-max(1, round(seconds * RATE_HZ)) :]] = True
    return window


def _label(role: str, report: EstimatorReport) -> str:
    return f"{role} ({report.name})" if report.name != role else role


def plot_shape(reports: Mapping[str, EstimatorReport], scenario: str, path: str | os.PathLike[str]) -> Path | None:
    """Top (x–y) and side (x–z) view of one static scenario; None where the split lacks it."""
    first = next(iter(reports.values()))
    run = _find(first, scenario)
    if run is None or not run.mask.any():
        return None
    window = _window(run, SHAPE_WINDOW_S)
    truth = frame_points(run.targets[window]).mean(axis=0)
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    top, side = fig.subplots(1, 2)
    shapes: list[tuple[str, FloatArray, str, str]] = [("truth", truth, "black", "-")]
    for role, report in reports.items():
        r = _find(report, scenario)
        if r is not None:
            color, style = _STYLES.get(role, ("tab:red", "-."))
            estimate = frame_points(r.predictions[window]).mean(axis=0)
            rmse_mm = float(np.sqrt(np.mean(point_errors_m(r.predictions[window], r.targets[window]) ** 2)) * 1e3)
            shapes.append((f"{_label(role, report)}: {rmse_mm:.0f} mm", estimate, color, style))
    for ax, (i, j), title in ((top, (0, 1), "top view (x–y)"), (side, (0, 2), "side view (x–z)")):
        for name, pts, color, style in shapes:
            curves = rod_curves(pts)
            for k, (rod, curve) in enumerate(curves.items()):
                ax.plot(curve[:, i], curve[:, j], color=color, linestyle=style, lw=1.6, label=name if k == 0 else None)
                ix = list(ROD_POINTS[rod])
                ax.plot(pts[ix, i], pts[ix, j], "o" if rod == "A" else "s", color=color, ms=4)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{'xyz'[i]} (m)")
        ax.set_ylabel(f"{'xyz'[j]} (m)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    top.legend(loc="best", fontsize=8)
    group = run.group
    fig.suptitle(f"{group}: mean shape over the last {SHAPE_WINDOW_S:g} s (rod A ●, rod B ■)")
    out = Path(path)
    fig.savefig(out, dpi=110)
    return out


def _time(run: RunResult) -> FloatArray:
    return np.asarray(run.times_s - run.times_s[0], dtype=np.float64)


def _masked(values: FloatArray, mask: npt.NDArray[np.bool_]) -> FloatArray:
    # NaN where unscored, so a line breaks there rather than drawing an unscored estimate.
    return np.where(mask, values, np.nan)


def plot_morph(
    reports: Mapping[str, EstimatorReport], path: str | os.PathLike[str], scenario: str = MORPH_SCENARIO
) -> Path | None:
    """Width W and frame-point RMSE through a morphing run; None where the split lacks it."""
    first = next(iter(reports.values()))
    run = _find(first, scenario)
    if run is None or not run.mask.any():
        return None
    t = _time(run)
    fig = Figure(figsize=(11, 6), layout="constrained")
    ax_w, ax_e = fig.subplots(2, 1, sharex=True)
    ax_w.plot(t, _masked(width_m(run.targets), run.mask), color="black", lw=1.6, label="truth")
    for role, report in reports.items():
        r = _find(report, scenario)
        if r is None:
            continue
        color, style = _STYLES.get(role, ("tab:red", "-."))
        ax_w.plot(t, _masked(width_m(r.predictions), r.mask), color=color, ls=style, label=_label(role, report))
        per_row_mm = np.sqrt(np.mean(point_errors_m(r.predictions, r.targets) ** 2, axis=1)) * 1e3
        ax_e.plot(t, _masked(per_row_mm, r.mask), color=color, ls=style, label=_label(role, report))
    ax_w.set_ylabel("width W (m)")
    ax_w.legend(loc="best", fontsize=8)
    ax_e.set_ylabel("frame-point RMSE (mm)")
    ax_e.set_xlabel("time (s)")
    for ax in (ax_w, ax_e):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{scenario}: width and shape error through the morphs")
    out = Path(path)
    fig.savefig(out, dpi=110)
    return out


def plot_yaw(
    reports: Mapping[str, EstimatorReport], path: str | os.PathLike[str], scenario: str = YAW_SCENARIO
) -> Path | None:
    """Yaw rate through a yawing run: truth, estimates and the raw gyro z (EMA α = 0.3); None if absent."""
    first = next(iter(reports.values()))
    run = _find(first, scenario)
    if run is None or not run.mask.any():
        return None
    t = _time(run)
    yaw = ANGULAR_VELOCITY_SLICE.start + 2
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    ax: Axes = fig.subplots()
    ax.plot(t, _masked(run.targets[:, yaw], run.mask), color="black", lw=1.8, label="truth (mocap)")
    imu = ema(run.inputs[:, 8], RAW_IMU_EMA_ALPHA, zero_phase=False)  # causal, as the paper plots it
    ax.plot(t, imu, color="tab:gray", lw=1.0, alpha=0.8, label=f"raw IMU z, EMA α = {RAW_IMU_EMA_ALPHA:g}")
    for role, report in reports.items():
        r = _find(report, scenario)
        if r is None:
            continue
        color, style = _STYLES.get(role, ("tab:red", "-."))
        rmse = float(np.sqrt(np.mean((r.predictions[r.mask, yaw] - r.targets[r.mask, yaw]) ** 2)))
        ax.plot(
            t,
            _masked(r.predictions[:, yaw], r.mask),
            color=color,
            ls=style,
            label=f"{_label(role, report)}: RMSE {np.degrees(rmse):.1f} °/s",
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("yaw rate (rad/s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{scenario}: yaw rate in the compliance-centric frame")
    out = Path(path)
    fig.savefig(out, dpi=110)
    return out


def plot_all(reports: Mapping[str, EstimatorReport], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Every figure the split allows, into ``out_dir``; the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path | None] = [plot_shape(reports, s, out / f"shape_{s}.png") for s in STATIC_SCENARIOS]
    written.append(plot_morph(reports, out / f"morph_{MORPH_SCENARIO}.png"))
    written.append(plot_yaw(reports, out / f"yaw_{YAW_SCENARIO}.png"))
    return [p for p in written if p is not None]


__all__: Sequence[str] = (
    "PeriodicSpline",
    "plot_all",
    "plot_morph",
    "plot_shape",
    "plot_yaw",
    "rod_curves",
)
