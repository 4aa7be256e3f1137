"""Scoring an estimator on a split: step it through every run, pool the errors into the rows of Table I.

Any *stepper* is scored the same way: an object with ``reset()`` and ``step(x[21]) -> y[45]`` (the loaded
artefact, :class:`policy.numpy_net.NumpyNet`, :class:`ModelStepper` around an eager model, the classical
baseline of :mod:`policy.baseline`). Per run it is reset, then stepped through every row in order, as the daemon
would step it: rows whose inputs have NaN are still stepped (with each missing input held at its last valid
value, zero before the first), because skipping them would change the recurrent state's timing; only rows with
``mask`` True (every input and target finite) are scored. A static run (the run's ``kind``) is scored on its last
:data:`STATIC_SCORED_S` seconds only, as the paper scores its static shapes on 5 s of a held shape: its start
holds the estimator's warm-up from the zero state and, where the take could not be aligned by motion (a still
run has none; the clock prior is used), targets shifted by the clocks' error across any transient (scenario E's
tendon coming off). The full-run figures are kept too (:meth:`RunResult.full_run_metrics`).

A scenario is the run's Table I ``label`` (bench/scenarios/*.yaml) or, without one, its scenario name; its errors
are pooled over its runs (:class:`~policy.evaluation.metrics.ErrorSums`). The summary rows are the mean and the
population standard deviation over the Table I scenarios (the paper's 42 ± 18 mm is the population figure);
scenarios without a label are listed apart and left out of the summary.

Headline figures (:meth:`EstimatorReport.headline`, what :mod:`policy.evaluation.targets` checks):

* frame points: the mean frame-point RMSE over the Table I rows, and as % of the 1 m span (paper 42 mm, 4.2 %);
* linear velocity: the mean forward (u_x) RMSE over the dynamic Table I rows, and as % of 0.4 m/s (paper
  (26 + 16 + 33) / 3 = 25 mm/s, 6.3 %);
* yaw rate: the mean yaw-rate RMSE over the Table I rows, and as % of 1 rad/s (paper 1.4 °/s = 0.024 rad/s);
* gravity: the mean gravity angle RMSE over the Table I rows (paper 1.5°).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Protocol

import numpy as np
import numpy.typing as npt

from goatd.base.contract import N_INPUTS, N_OUTPUTS, RATE_HZ
from goatd.control.settings import ControlSettings
from goatd.daemon.estimate import GyroCorrection
from policy.data.build import RunData
from policy.evaluation.metrics import METRICS, ErrorSums, EvaluationError, FloatArray

if TYPE_CHECKING:
    from policy.model import BeliefEncoder

SPAN_M: Final = 1.0
"""The robot's span (the circle's diameter): the scale of the frame-point headline."""
MAX_SPEED_M_S: Final = 0.4
"""The highest commanded forward speed: the scale of the linear-velocity headline."""
MAX_YAW_RATE_RAD_S: Final = 1.0
"""The highest commanded yaw rate: the scale of the yaw-rate headline."""
STATIC_SCORED_S: Final = 30.0
"""Seconds at the end of a static run that are scored (the paper: 5 s of each static shape)."""


class Stepper(Protocol):
    """What the evaluation steps: a recurrent estimator with its state inside."""

    def reset(self) -> None: ...

    def step(self, x: FloatArray) -> npt.ArrayLike: ...


class ModelStepper:
    """An eager :class:`policy.model.BeliefEncoder` as a stepper (its ``forward_step`` on raw SI vectors)."""

    def __init__(self, model: BeliefEncoder) -> None:
        # Lazily: scoring an artefact or the baseline needs no eager model, and torch costs seconds to import.
        import torch  # noqa: PLC0415

        self._torch = torch
        self.model = model.eval()
        self._h = model.initial_state()

    def reset(self) -> None:
        self._h = self.model.initial_state()

    def step(self, x: FloatArray) -> FloatArray:
        torch = self._torch
        with torch.no_grad():
            x_t = torch.as_tensor(np.asarray(x, dtype=np.float32))
            y, self._h = self.model.forward_step(x_t, self._h)
        return np.asarray(y.numpy(), dtype=np.float64)


class GyroCorrectedStepper:
    """A stepper followed by the daemon's gyro correction (goatd.daemon.estimate.GyroCorrection, the configured
    defaults): the estimate ``goatd run``'s PID sees, scored on the same runs as the network alone."""

    def __init__(self, inner: Stepper, control: ControlSettings | None = None) -> None:
        settings = control or ControlSettings()
        self.inner = inner
        self.gyro = GyroCorrection(settings.gyro_correction_s, 1.0 / RATE_HZ, settings.gyro_correction_max_rad_s)

    def reset(self) -> None:
        self.inner.reset()
        self.gyro.reset()

    def step(self, x: FloatArray) -> FloatArray:
        y = np.asarray(self.inner.step(x), dtype=np.float64)
        return self.gyro.apply(np.asarray(x, dtype=np.float64), y) if bool(np.isfinite(y).all()) else y


# --- stepping -----------------------------------------------------------------------------------------------


def held_inputs(inputs: npt.ArrayLike) -> FloatArray:
    """(N, 21) with each NaN replaced by its channel's last finite value, or 0 before the first one."""
    x = np.array(inputs, dtype=np.float64)
    finite = np.isfinite(x)
    rows = np.arange(x.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(finite, rows, -1), axis=0)
    held = np.take_along_axis(x, np.maximum(last, 0), axis=0)
    return np.asarray(np.where(last >= 0, held, 0.0), dtype=np.float64)


def predict(stepper: Stepper, run: RunData) -> FloatArray:
    """(N, 45) outputs of ``stepper`` over every row of ``run``, from a reset."""
    x = held_inputs(run.inputs)
    if x.shape[1:] != (N_INPUTS,):
        raise EvaluationError(f"{run.name}: inputs of shape {x.shape}, expected (N, {N_INPUTS})")
    out = np.empty((x.shape[0], N_OUTPUTS))
    stepper.reset()
    for k in range(x.shape[0]):
        y = np.asarray(stepper.step(x[k]), dtype=np.float64)
        if y.shape != (N_OUTPUTS,):
            raise EvaluationError(f"the stepper returned shape {y.shape}, expected ({N_OUTPUTS},)")
        out[k] = y
    return out


# --- results ------------------------------------------------------------------------------------------------


def scenario_key(run: RunData) -> str:
    """The Table I row a run belongs to: its label, else its scenario name, else its own name."""
    label = run.meta.get("label")
    if label:
        return str(label)
    scenario = run.meta.get("scenario")
    return str(scenario) if scenario else run.name


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    name: str
    scenario: str
    group: str
    kind: str
    in_table: bool
    """True where the run has a Table I label."""
    times_s: FloatArray
    inputs: FloatArray
    """(N, 21) as stepped (NaN held)."""
    predictions: FloatArray
    targets: FloatArray
    mask: npt.NDArray[np.bool_]
    errors: ErrorSums

    def metrics(self) -> dict[str, float]:
        """The scored rows' metrics."""
        return self.errors.metrics()

    def full_run_metrics(self) -> dict[str, float]:
        """Every valid row of the run, the static runs' first seconds included."""
        valid = np.all(np.isfinite(self.targets), axis=1) & np.all(np.isfinite(self.predictions), axis=1)
        return ErrorSums.of(self.predictions[valid], self.targets[valid]).metrics()


@dataclass(frozen=True, slots=True)
class ScenarioResult:
    group: str
    scenarios: tuple[str, ...]
    kind: str
    in_table: bool
    runs: tuple[str, ...]
    errors: ErrorSums

    def metrics(self) -> dict[str, float]:
        return self.errors.metrics()


def _nanstat(fn: Callable[[FloatArray], Any], values: FloatArray) -> float:
    return float(fn(values)) if np.isfinite(values).any() else math.nan


@dataclass(frozen=True, slots=True, eq=False)
class EstimatorReport:
    """One estimator's scores over a split."""

    name: str
    source: str
    runs: tuple[RunResult, ...]
    scenarios: tuple[ScenarioResult, ...]
    """Table I rows first (in scenario-name order, which is the paper's row order), then the others."""

    @property
    def table_rows(self) -> tuple[ScenarioResult, ...]:
        return tuple(s for s in self.scenarios if s.in_table)

    @property
    def other_rows(self) -> tuple[ScenarioResult, ...]:
        return tuple(s for s in self.scenarios if not s.in_table)

    def summary(self) -> tuple[dict[str, float], dict[str, float]]:
        """Mean and population standard deviation of every metric over the Table I rows."""
        rows = self.table_rows or self.scenarios
        values = {k: np.array([s.metrics()[k] for s in rows], dtype=np.float64) for k in METRICS}
        mean = {k: _nanstat(np.nanmean, v) for k, v in values.items()}
        std = {k: _nanstat(np.nanstd, v) for k, v in values.items()}
        return mean, std

    def scenario(self, prefix_or_name: str) -> ScenarioResult | None:
        """The row whose label starts with ``prefix_or_name`` ("(E)") or that holds that scenario name."""
        for s in self.scenarios:
            if s.group.startswith(prefix_or_name) or prefix_or_name in s.scenarios:
                return s
        return None

    def headline(self) -> dict[str, float]:
        """The headline figures (see the module's docstring), each also as a share of its scale."""
        mean, _ = self.summary()
        rows = self.table_rows or self.scenarios
        dynamic = [s for s in rows if s.kind == "dynamic"] or list(rows)
        forward = _nanstat(np.nanmean, np.array([s.metrics()["u_x_mm_s"] for s in dynamic], dtype=np.float64))
        yaw_rad_s = math.radians(mean["yaw_rate_deg_s"])
        return {
            "frame_points_mm": mean["frame_points_mm"],
            "frame_points_pct_span": mean["frame_points_mm"] / (SPAN_M * 1000.0) * 100.0,
            "linear_velocity_mm_s": forward,
            "linear_velocity_pct_max": forward / (MAX_SPEED_M_S * 1000.0) * 100.0,
            "yaw_rate_deg_s": mean["yaw_rate_deg_s"],
            "yaw_rate_rad_s": yaw_rad_s,
            "yaw_rate_pct_max": yaw_rad_s / MAX_YAW_RATE_RAD_S * 100.0,
            "gravity_deg": mean["gravity_deg"],
            "width_mm": mean["width_mm"],
        }


def scenario_frame_points_mm(report: EstimatorReport | None, row: str) -> float:
    """The frame-point RMSE of one row (see :meth:`EstimatorReport.scenario`); NaN without a report or the row."""
    if report is None:
        return math.nan
    s = report.scenario(row)
    return s.metrics()["frame_points_mm"] if s is not None else math.nan


# --- scoring ------------------------------------------------------------------------------------------------


def scored_mask(run: RunData) -> npt.NDArray[np.bool_]:
    """The rows a run is scored on: valid ones, and for a static run only its last :data:`STATIC_SCORED_S`."""
    mask = run.mask.copy()
    if run.meta.get("kind") == "static" and run.times_s.size:
        mask &= run.times_s >= run.times_s[-1] - STATIC_SCORED_S
    return mask


def evaluate(stepper: Stepper, runs: Sequence[RunData], *, name: str, source: str = "") -> EstimatorReport:
    """Step ``stepper`` through every run and score it; :class:`EvaluationError` for an empty split."""
    if not runs:
        raise EvaluationError("no runs to evaluate (is the test split empty?)")
    results = []
    for run in runs:
        predictions = predict(stepper, run)
        mask = scored_mask(run)
        results.append(
            RunResult(
                name=run.name,
                scenario=str(run.meta.get("scenario") or run.name),
                group=scenario_key(run),
                kind=str(run.meta.get("kind") or ""),
                in_table=bool(run.meta.get("label")),
                times_s=run.times_s,
                inputs=held_inputs(run.inputs),
                predictions=predictions,
                targets=run.targets,
                mask=mask,
                errors=ErrorSums.of(predictions[mask], run.targets[mask]),
            )
        )
    return EstimatorReport(name=name, source=source, runs=tuple(results), scenarios=group_runs(results))


def group_runs(results: Iterable[RunResult]) -> tuple[ScenarioResult, ...]:
    """Pool runs by :func:`scenario_key`; Table I rows first, each part ordered by its first scenario name."""
    groups: dict[str, list[RunResult]] = {}
    for r in results:
        groups.setdefault(r.group, []).append(r)
    rows = []
    for group, members in groups.items():
        total = ErrorSums()
        for r in members:
            total = total + r.errors
        kinds = sorted({r.kind for r in members})
        rows.append(
            ScenarioResult(
                group=group,
                scenarios=tuple(sorted({r.scenario for r in members})),
                kind=kinds[0] if len(kinds) == 1 else "/".join(kinds),
                in_table=all(r.in_table for r in members),
                runs=tuple(r.name for r in members),
                errors=total,
            )
        )
    rows.sort(key=lambda s: (not s.in_table, s.scenarios[0], s.group))
    return tuple(rows)
