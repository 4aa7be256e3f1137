"""The daemon's estimate path: the 21 inputs in, the estimate the PID and the mixer use out.

One object, so that the daemon's control tick (goatd.daemon.controller) and the simulator's estimator-driven
rollouts (bench.sim.play.EstimatorDriver, DAgger's data) compute the same estimate from the same inputs. Per
step::

    network     one step of the artefact, hidden state held (a non-finite output is a fault: the caller resets)
    gyro        GyroCorrection: the slow part of the rotation about the vertical taken from the payload's gyro
    width       WidthSource: eq. 5 on the frame points, last good / fallback, or fixed
    velocities  the frame's forward speed and yaw rate for the PID (eqs. 2-3)

Why the gyro correction. The network reads the frame's motion mostly from what the wheels do, so it under-reads
any turning the wheels do not explain: a weak wheel's drift, a wheel slipping in fast yaw (the live evaluation:
0.014 rad/s read of a true 0.056). The IMU hangs on tendons inside the frame: the payload sways, so its gyro is
a poor reading of the frame from one tick to the next (rate errors of 0.1-0.25 rad/s while driving), but it
cannot turn away from the frame for good, so over seconds the payload turns exactly as much as the frame does
about the vertical. A complementary filter keeps the network's fast answer and takes the slow one from the gyro:
the correction c is (gyro's vertical rate − estimate's vertical rate) through a low-pass, and c times the
vertical (the estimate's own gravity direction, in the frame) is added to the estimated angular velocity.

The low-pass is two first-order stages of time constant τ each (critically damped: 95 % of a step in 4.7 τ).
What it filters is mostly the payload twisting on its cords at 4-10 Hz, 0.4-0.8 rad/s RMS while driving (the
DAgger rollouts); one stage of 2 s let 0.007-0.014 rad/s of it through, and live, closed through the PID at the
paper's gains, that doubled the frame's 3 Hz rocking; two stages of 1 s let a tenth of that through and settle
as fast.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from goatd.base.contract import (
    ANGULAR_VELOCITY_SLICE,
    GRAVITY_SLICE,
    IMU_GRAVITY_SLICE,
    IMU_RATE_SLICE,
    LINEAR_VELOCITY_SLICE,
    RATE_HZ,
    WIDTH_LEFT_POINTS,
    WIDTH_RIGHT_POINTS,
)
from goatd.control.mixing import WidthReading, WidthSource
from goatd.control.pid import estimated_velocities
from goatd.control.settings import ControlSettings

FloatArray = npt.NDArray[np.float64]


class Estimator(Protocol):
    """What the estimate path needs of policy.export.LoadedEstimator (a test passes a double)."""

    metadata: dict[str, object]

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]: ...

    def reset(self) -> None: ...


def width_points(metadata: dict[str, object]) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Which frame points are left and right for eq. 5, from the artefact's contract (goatd.base.contract's own as a
    fallback for an estimator without one, such as a test double)."""
    contract = metadata.get("contract")
    if isinstance(contract, dict):
        left, right = contract.get("width_left_points"), contract.get("width_right_points")
        if isinstance(left, list) and isinstance(right, list):
            return tuple(int(i) for i in left), tuple(int(i) for i in right)
    return WIDTH_LEFT_POINTS, WIDTH_RIGHT_POINTS


def vertical_rate_rad_s(gravity: npt.ArrayLike, angular_velocity_rad_s: npt.ArrayLike) -> float:
    """Rate of turn about the world's vertical (up positive) of a body whose gravity direction and angular velocity
    are given in its own frame: −ĝ · ω (ĝ normalised; NaN for a zero or non-finite ĝ)."""
    g = np.asarray(gravity, dtype=np.float64)
    norm = float(np.linalg.norm(g))
    if not math.isfinite(norm) or norm <= 0.0:
        return math.nan
    return -float(np.dot(g, np.asarray(angular_velocity_rad_s, dtype=np.float64))) / norm


class GyroCorrection:
    """The complementary filter on the estimate's rotation about the vertical (module docstring: why).

    ``time_constant_s`` τ of each of the two low-pass stages (0 turns it off: :meth:`apply` returns the estimate
    as it is); ``limit_rad_s`` bounds the correction, so a gyro gone wrong (a bias step, a saturated axis) can move
    the estimate by no more than that. A step with a non-finite gyro keeps the correction as it is and still
    applies it; an estimate without a usable gravity direction is passed on as it is.
    """

    def __init__(self, time_constant_s: float, period_s: float, limit_rad_s: float) -> None:
        self.enabled = time_constant_s > 0.0
        self._alpha = 1.0 - math.exp(-period_s / time_constant_s) if self.enabled else 0.0
        self._limit = float(limit_rad_s)
        self._first = 0.0
        self.value_rad_s = 0.0
        """The correction now: rad/s about the vertical, counter-clockwise seen from above positive."""

    def reset(self) -> None:
        self._first = self.value_rad_s = 0.0

    def apply(self, x: FloatArray, outputs: FloatArray) -> FloatArray:
        """``outputs`` (the network's 45) with the correction updated from this step's inputs ``x`` and added."""
        if not self.enabled:
            return outputs
        norm = float(np.linalg.norm(outputs[GRAVITY_SLICE]))
        if not math.isfinite(norm) or norm <= 0.0:
            return outputs
        up = -outputs[GRAVITY_SLICE] / norm
        measured = vertical_rate_rad_s(x[IMU_GRAVITY_SLICE], x[IMU_RATE_SLICE])
        estimated = float(np.dot(up, outputs[ANGULAR_VELOCITY_SLICE]))
        if math.isfinite(measured) and math.isfinite(estimated):
            limit, a = self._limit, self._alpha
            self._first = min(limit, max(-limit, self._first + a * (measured - estimated - self._first)))
            self.value_rad_s = min(limit, max(-limit, self.value_rad_s + a * (self._first - self.value_rad_s)))
        if self.value_rad_s == 0.0:
            return outputs
        corrected = outputs.copy()
        corrected[ANGULAR_VELOCITY_SLICE] += self.value_rad_s * up
        return corrected


@dataclass(frozen=True, slots=True)
class Estimate:
    """One step of the estimate path."""

    outputs: FloatArray | None
    """The 45 outputs the daemon uses (the network's, gyro-corrected), or None where the step gave none."""
    width: WidthReading
    lin_m_s: float
    """Estimated forward speed (NaN without outputs)."""
    yaw_rad_s: float
    """Estimated yaw rate about the frame's Z (NaN without outputs)."""
    side_m_s: float
    """Estimated side speed, the frame's y, left positive (NaN without outputs)."""
    fault: str | None
    """estimator.inputs (not stepped: an input missing or non-finite), estimator.nonfinite, estimator.width
    (outputs given but W implausible); on the last two the caller resets (:meth:`EstimatePath.reset`)."""
    policy_s: float
    """Time spent in the network's step."""


def trained_rate_hz(metadata: dict[str, object]) -> float:
    """The rate the estimator was trained at, from its artefact's contract (goatd.base.contract's as a fallback)."""
    contract = metadata.get("contract")
    rate = contract.get("rate_hz") if isinstance(contract, dict) else None
    return float(rate) if isinstance(rate, int | float) and rate > 0 else RATE_HZ


def network_stride(control_rate_hz: float, metadata: dict[str, object]) -> int:
    """Ticks per network step that step the network at its trained rate (the nearest whole number, at least 1)."""
    return max(1, round(control_rate_hz / trained_rate_hz(metadata)))


class EstimatePath:
    """Network, gyro correction, width and velocities, step by step (module docstring).

    ``stride``: the network is stepped on every stride-th tick with usable inputs, its outputs held in between
    (the gyro correction, W and the velocities still follow every tick); 1 steps it every tick."""

    def __init__(self, estimator: Estimator, control: ControlSettings, *, stride: int = 1) -> None:
        if stride < 1:
            raise ValueError(f"stride must be at least 1, not {stride}")
        self.estimator = estimator
        self.stride = stride
        self.width = WidthSource.from_settings(control, *width_points(estimator.metadata))
        self.gyro = GyroCorrection(control.gyro_correction_s, control.period_s, control.gyro_correction_max_rad_s)
        self._held: FloatArray | None = None
        self._ticks_to_step = 0

    def reset(self) -> None:
        """A fresh hidden state and no gyro correction (it was learned against the old state's estimates)."""
        self.estimator.reset()
        self.gyro.reset()
        self._held = None
        self._ticks_to_step = 0

    def step(self, x: FloatArray | None) -> Estimate:
        """One step on the 21 inputs ``x``; None or a non-finite vector is not stepped (fault estimator.inputs)."""
        outputs: FloatArray | None = None
        fault: str | None = None
        policy_s = 0.0
        if x is not None and bool(np.isfinite(x).all()):
            if self._held is None or self._ticks_to_step == 0:
                started = time.perf_counter()
                y = np.asarray(self.estimator.step(x), dtype=np.float64)
                policy_s = time.perf_counter() - started
                self._held, self._ticks_to_step = y, self.stride - 1
            else:
                y = self._held
                self._ticks_to_step -= 1
            if bool(np.isfinite(y).all()):
                outputs = self.gyro.apply(x, y)
            else:
                fault = "estimator.nonfinite"
        else:
            fault = "estimator.inputs"
        reading = self.width.update(outputs)
        if reading.rejected and outputs is not None:
            fault = "estimator.width"
        lin, yaw = estimated_velocities(outputs) if outputs is not None else (math.nan, math.nan)
        side = float(outputs[LINEAR_VELOCITY_SLICE][1]) if outputs is not None else math.nan
        return Estimate(outputs, reading, lin, yaw, side, fault, policy_s)
