"""The classical baseline the learned estimator is measured against: a rigid body and a tendon-length shape map.

It sees the same 21 inputs and is fitted on the same training split, and it has the learned estimator's
stepper interface (``reset()``, ``step(x[21]) -> y[45]``), so :mod:`policy.evaluation` scores both alike. Each
part is what a careful engineer would build without learning, calibrated by least squares where a constant is
unknown:

* **Sensor → frame rotation** R (fixed: the rigid assumption). The IMU sits in the payload, not on the frame;
  R is the least-squares rotation (Kabsch/Wahba) taking the IMU's gravity direction onto the frame's and the
  gyro's rotation axis onto the frame's, over the training rows, pulled towards the identity by a weak prior
  (:data:`ROTATION_PRIOR`) so that a split without turning about some axis cannot rotate that axis at random.
* **Gravity**: a complementary filter in the sensor frame. Predict by integrating the gyro (a world-fixed
  vector seen from the body turns by −ω dt), correct towards the accelerometer's gravity direction −f/‖f‖ with
  the weight Δt/τ (τ = :data:`GRAVITY_TIME_CONSTANT_S`), only while ‖f‖ is within :data:`ACCEL_GATE_M_S2` of g
  (a driving or swaying payload's specific force is not gravity). Output ``R g``. The specific force is
  rebuilt from the inputs: f = a_lin − g·ĝ_MTi (policy.inputs adds g·ĝ_MTi to the raw accelerometer).
* **Velocities**: wheel odometry with no slip and no side motion: u_x = k · mean of the four rim speeds (k fitted
  by least squares: the wheels do not point straight ahead in every shape), u_y = u_z = 0. Angular velocity:
  the gyro rotated into the frame, ``R ω``. The payload sways and bounces on its cords, which the gyro sees and
  the frame does not do; a rigid body cannot tell the two apart, so both the gyro and the rim speed go through a
  causal EMA whose α (one for the rates, one for the speed) is chosen on the training split from
  :data:`EMA_ALPHAS` by least RMSE, as one would tune it in the lab.
* **Shape**: the "tendon length decides the shape" map the paper argues against: each of the 36 frame-point
  coordinates a polynomial (total degree :data:`SHAPE_DEGREE`) in the two standardised tendon lengths, fitted by
  least squares on every scored training row. With a detached tendon (scenario E) the encoder still reports
  the old length, and the map answers with the shape that length used to mean (D).

The training rows include runs with detached tendons: the map is fitted on all of them, as the network is,
rather than on hand-picked good rows; that pulls its answer for E slightly towards the truth, in its favour.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

from goatd.base.contract import (
    ANGULAR_VELOCITY_SLICE,
    FRAME_POINT_SLICE,
    GRAVITY_SLICE,
    IMU_GRAVITY_SLICE,
    IMU_LINEAR_ACCEL_SLICE,
    IMU_RATE_SLICE,
    LINEAR_VELOCITY_SLICE,
    N_INPUTS,
    N_OUTPUTS,
    RATE_HZ,
    UNTRUSTED_INPUTS,
    WHEEL_VELOCITY_SLICE,
)
from goatd.base.errors import GoatdError
from policy.data.build import RunData
from policy.inputs import GRAVITY_M_S2

FloatArray = npt.NDArray[np.float64]

TENDON_LENGTH: Final = slice(UNTRUSTED_INPUTS[0], UNTRUSTED_INPUTS[-1] + 1)

SHAPE_DEGREE: Final = 2
"""Total degree of the tendon-length polynomial: 6 terms for two lengths. The frame bends smoothly with the
lengths between the four shapes; a cubic adds little on the training rows and swings between them."""
SHAPE_RIDGE: Final = 1e-6
"""Tikhonov weight on the standardised polynomial's coefficients: keeps a split with few shapes solvable."""
GRAVITY_TIME_CONSTANT_S: Final = 0.5
"""The accelerometer's pull on the gravity estimate: slow enough to ride out the payload's bounce (~1-2 Hz),
fast enough to follow a shape change's tilt within a second or two."""
ACCEL_GATE_M_S2: Final = 1.0
"""Accelerometer corrections are applied only while ‖f‖ is within this of g."""
ROTATION_PRIOR: Final = 0.01
"""Weight of the identity in the sensor → frame rotation fit, against 1 for each kind of measured pair: it
biases a measured tilt by about 2 % towards zero (0.06° of 3°), and decides any axis the data leaves free."""
MIN_TURN_RAD_S: Final = 0.1
"""Rows turning slower than this give no rotation axis to the rotation fit (the gyro's noise would dominate)."""

EMA_ALPHAS: Final = (1.0, 0.7, 0.5, 0.35, 0.25, 0.15, 0.1, 0.05)
"""Candidate EMA weights for the gyro and the rim speed (1: unfiltered)."""

GravitySource = Literal["accelerometer", "mti"]


class BaselineError(GoatdError):
    """The training split cannot calibrate the baseline (no scored rows)."""


# --- fitting ------------------------------------------------------------------------------------------------


def fit_rotation(pairs: Sequence[tuple[npt.ArrayLike, npt.ArrayLike]], prior: float = ROTATION_PRIOR) -> FloatArray:
    """The rotation R minimising Σ_sets mean_rows ‖R a − b‖² + prior · ‖R − I‖²; ``pairs`` of (a, b), (N, 3) each.

    Kabsch: with M = Σ_sets mean(b aᵀ) + prior · I = U S Vᵀ, R = U diag(1, 1, det(U Vᵀ)) Vᵀ.
    """
    m = prior * np.eye(3)
    for a, b in pairs:
        a_arr, b_arr = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        if a_arr.shape[0]:
            m += np.einsum("ni,nj->ij", b_arr, a_arr) / a_arr.shape[0]
    u, _, vt = np.linalg.svd(m)
    d = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)) or 1.0)])
    return np.asarray(u @ d @ vt, dtype=np.float64)


def polynomial_terms(u: npt.ArrayLike, degree: int) -> FloatArray:
    """(N, T) monomials of total degree ≤ ``degree`` of (N, 2) values: 1, u0, u1, u0², u0·u1, u1², ..."""
    v = np.atleast_2d(np.asarray(u, dtype=np.float64))
    columns = [v[:, 0] ** (d - j) * v[:, 1] ** j for d in range(degree + 1) for j in range(d + 1)]
    return np.stack(columns, axis=1)


@dataclass(frozen=True, slots=True)
class TendonShapeMap:
    """Frame points (36) as a polynomial in the two tendon lengths."""

    mean_m: FloatArray
    scale_m: FloatArray
    coefficients: FloatArray
    """(T, 36) on the standardised lengths."""
    degree: int

    @classmethod
    def fit(
        cls, tendon_m: npt.ArrayLike, points_m: npt.ArrayLike, degree: int = SHAPE_DEGREE, ridge: float = SHAPE_RIDGE
    ) -> TendonShapeMap:
        """Least squares of (N, 36) point coordinates on the polynomial terms of (N, 2) tendon lengths."""
        u = np.asarray(tendon_m, dtype=np.float64)
        y = np.asarray(points_m, dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != 2 or y.shape[0] != u.shape[0] or u.shape[0] == 0:
            raise BaselineError(f"need (N, 2) tendon lengths and (N, 36) points with N > 0, got {u.shape}, {y.shape}")
        mean = u.mean(axis=0)
        std = u.std(axis=0)
        # A length constant over the split (one shape only) is centred, not scaled, as the network's normaliser.
        scale = np.where(std > 1e-9, std, 1.0)
        a = polynomial_terms((u - mean) / scale, degree)
        gram = a.T @ a / a.shape[0] + ridge * np.eye(a.shape[1])
        coefficients = np.linalg.solve(gram, a.T @ y / a.shape[0])
        return cls(mean, scale, coefficients, degree)

    def __call__(self, tendon_m: npt.ArrayLike) -> FloatArray:
        """(N, 36), or (36,) for one pair of lengths."""
        u = np.asarray(tendon_m, dtype=np.float64)
        out = polynomial_terms((np.atleast_2d(u) - self.mean_m) / self.scale_m, self.degree) @ self.coefficients
        return np.asarray(out[0] if u.ndim == 1 else out, dtype=np.float64)


def _scored(runs: Sequence[RunData]) -> tuple[FloatArray, FloatArray]:
    xs = [r.inputs[r.mask] for r in runs]
    ys = [r.targets[r.mask] for r in runs]
    if not xs or sum(x.shape[0] for x in xs) == 0:
        raise BaselineError("the training split has no scored rows to calibrate the baseline on")
    return np.concatenate(xs), np.concatenate(ys)


def _unit_rows(v: FloatArray) -> FloatArray:
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return np.asarray(v / np.where(norm > 0.0, norm, 1.0), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class BaselineCalibration:
    """What :func:`fit` finds on the training split."""

    rotation: FloatArray
    """(3, 3) sensor → frame."""
    forward_gain: float
    """Frame forward speed per unit of mean rim speed."""
    shape: TendonShapeMap
    rows: int
    rate_alpha: float = 1.0
    """EMA weight on the gyro."""
    speed_alpha: float = 1.0
    """EMA weight on the mean rim speed."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "rotation_sensor_to_frame": self.rotation.tolist(),
            "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(self.rotation) - 1.0) / 2.0, -1.0, 1.0)))),
            "forward_gain": self.forward_gain,
            "shape_degree": self.shape.degree,
            "rate_alpha": self.rate_alpha,
            "speed_alpha": self.speed_alpha,
            "rows": self.rows,
        }


def calibrate(train_runs: Sequence[RunData], *, degree: int = SHAPE_DEGREE) -> BaselineCalibration:
    """Fit the rotation, the odometry gain and the shape map on the scored rows of ``train_runs``."""
    x, y = _scored(train_runs)
    turning = np.linalg.norm(y[:, ANGULAR_VELOCITY_SLICE], axis=1) > MIN_TURN_RAD_S
    rotation = fit_rotation(
        [
            (_unit_rows(x[:, IMU_GRAVITY_SLICE]), _unit_rows(y[:, GRAVITY_SLICE])),
            (_unit_rows(x[turning, IMU_RATE_SLICE]), _unit_rows(y[turning][:, ANGULAR_VELOCITY_SLICE])),
        ]
    )
    rim = x[:, WHEEL_VELOCITY_SLICE].mean(axis=1)
    energy = float(rim @ rim)
    # Without driving in the split there is nothing to fit: the rim speed is then taken at face value.
    gain = float(rim @ y[:, LINEAR_VELOCITY_SLICE.start]) / energy if energy > 1e-6 else 1.0
    shape = TendonShapeMap.fit(x[:, TENDON_LENGTH], y[:, FRAME_POINT_SLICE], degree)

    def rate_error(alpha: float) -> float:
        errors = [
            (causal_ema(r.inputs[:, IMU_RATE_SLICE], alpha) @ rotation.T)[r.mask]
            - r.targets[r.mask][:, ANGULAR_VELOCITY_SLICE]
            for r in train_runs
        ]
        return float(np.mean(np.concatenate(errors) ** 2))

    def speed_error(alpha: float) -> float:
        errors = [
            gain * causal_ema(r.inputs[:, WHEEL_VELOCITY_SLICE].mean(axis=1), alpha)[r.mask]
            - r.targets[r.mask][:, LINEAR_VELOCITY_SLICE.start]
            for r in train_runs
        ]
        return float(np.mean(np.concatenate(errors) ** 2))

    rate_alpha = min(EMA_ALPHAS, key=rate_error)
    speed_alpha = min(EMA_ALPHAS, key=speed_error)
    return BaselineCalibration(rotation, gain, shape, int(x.shape[0]), rate_alpha, speed_alpha)


def causal_ema(values: npt.ArrayLike, alpha: float) -> FloatArray:
    """y_k = α x_k + (1 − α) y_{k−1} along axis 0, started at the first finite value; NaN samples hold y.

    The same recurrence as :class:`Ema`, over a whole run at once (for the calibration)."""
    x = np.asarray(values, dtype=np.float64)
    ema = Ema(alpha)
    return np.stack([ema(row) for row in x]) if x.shape[0] else x.copy()


class Ema:
    """A causal exponential moving average of a scalar or vector stream, restarted by :meth:`reset`."""

    def __init__(self, alpha: float) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], not {alpha}")
        self.alpha = alpha
        self.value: FloatArray | None = None

    def reset(self) -> None:
        self.value = None

    def __call__(self, x: npt.ArrayLike) -> FloatArray:
        v = np.asarray(x, dtype=np.float64)
        if self.value is None:
            self.value = np.where(np.isfinite(v), v, 0.0)
        else:
            self.value = np.where(np.isfinite(v), self.value + self.alpha * (v - self.value), self.value)
        return self.value.copy()


# --- the filter ---------------------------------------------------------------------------------------------


def rotate(v: FloatArray, rotation_vector: FloatArray) -> FloatArray:
    """``v`` rotated by the rotation vector (axis × angle, rad): Rodrigues' formula."""
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-12:
        return v.copy()
    k = rotation_vector / angle
    c, s = np.cos(angle), np.sin(angle)
    return np.asarray(v * c + np.cross(k, v) * s + k * float(k @ v) * (1.0 - c), dtype=np.float64)


class GravityFilter:
    """Complementary filter for the direction of gravity in the sensor frame (see the module docstring)."""

    def __init__(
        self,
        *,
        dt_s: float = 1.0 / RATE_HZ,
        time_constant_s: float = GRAVITY_TIME_CONSTANT_S,
        gate_m_s2: float = ACCEL_GATE_M_S2,
        source: GravitySource = "accelerometer",
    ) -> None:
        self.dt_s = dt_s
        self.weight = min(1.0, dt_s / time_constant_s)
        self.gate_m_s2 = gate_m_s2
        self.source = source
        self.gravity: FloatArray | None = None

    def reset(self) -> None:
        self.gravity = None

    def measurement(self, x: FloatArray) -> FloatArray | None:
        """The gravity direction this sample measures, or None where it cannot be trusted."""
        if self.source == "mti":
            return _unit(np.asarray(x[IMU_GRAVITY_SLICE], dtype=np.float64))
        specific_force = x[IMU_LINEAR_ACCEL_SLICE] - GRAVITY_M_S2 * x[IMU_GRAVITY_SLICE]
        magnitude = float(np.linalg.norm(specific_force))
        if abs(magnitude - GRAVITY_M_S2) > self.gate_m_s2:
            return None
        return np.asarray(-specific_force / magnitude, dtype=np.float64)

    def step(self, x: FloatArray) -> FloatArray:
        measured = self.measurement(x)
        if self.gravity is None:
            # Started from the first trusted measurement; before one arrives, the MTi's own orientation.
            self.gravity = (
                measured if measured is not None else _unit(np.asarray(x[IMU_GRAVITY_SLICE], dtype=np.float64))
            )
            return self.gravity.copy()
        predicted = rotate(self.gravity, -np.asarray(x[IMU_RATE_SLICE], dtype=np.float64) * self.dt_s)
        if measured is not None:
            predicted = predicted + self.weight * (measured - predicted)
        self.gravity = _unit(predicted)
        return self.gravity.copy()


def _unit(v: FloatArray) -> FloatArray:
    norm = float(np.linalg.norm(v))
    return np.asarray(v / norm, dtype=np.float64) if norm > 1e-12 else np.array([0.0, 0.0, -1.0])


class ClassicalBaseline:
    """The baseline as a stepper: ``reset()``, ``step(x[21]) -> y[45]``."""

    def __init__(self, calibration: BaselineCalibration, *, gravity_source: GravitySource = "accelerometer") -> None:
        self.calibration = calibration
        self.filter = GravityFilter(source=gravity_source)
        self.rate = Ema(calibration.rate_alpha)
        self.speed = Ema(calibration.speed_alpha)

    def reset(self) -> None:
        self.filter.reset()
        self.rate.reset()
        self.speed.reset()

    def step(self, x: npt.ArrayLike) -> FloatArray:
        v = np.asarray(x, dtype=np.float64)
        if v.shape != (N_INPUTS,):
            raise BaselineError(f"expected {N_INPUTS} inputs, got shape {v.shape}")
        c = self.calibration
        y = np.zeros(N_OUTPUTS)
        y[FRAME_POINT_SLICE] = c.shape(v[TENDON_LENGTH])
        y[LINEAR_VELOCITY_SLICE.start] = c.forward_gain * float(self.speed(v[WHEEL_VELOCITY_SLICE].mean()))
        y[ANGULAR_VELOCITY_SLICE] = c.rotation @ self.rate(v[IMU_RATE_SLICE])
        y[GRAVITY_SLICE] = c.rotation @ self.filter.step(v)
        return y


def fit(
    train_runs: Sequence[RunData], *, degree: int = SHAPE_DEGREE, gravity_source: GravitySource = "accelerometer"
) -> ClassicalBaseline:
    """The baseline calibrated on ``train_runs`` (:class:`BaselineError` if they have no scored rows)."""
    return ClassicalBaseline(calibrate(train_runs, degree=degree), gravity_source=gravity_source)
