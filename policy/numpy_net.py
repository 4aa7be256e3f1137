"""The trained belief encoder written out in numpy (float32), without torch.

Two uses: the latency floor the exported artefact is measured against (``make bench``), and an independent
implementation of the equations in :mod:`policy.model` that the tests hold the artefact to. It reads the weights
from a state dict, the eager model's (``model.state_dict()``) or the loaded artefact's
(``LoadedEstimator.state_dict()``), with the architecture from ``EncoderConfig.to_dict()`` or the artefact's
metadata.

Also here, because it has no torch in it: the one check both run-time steppers apply to an input vector.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final, cast

import numpy as np
import numpy.typing as npt

from goatd.base.contract import N_INPUTS, N_OUTPUTS, UNTRUSTED_INPUTS
from goatd.base.errors import GoatdError

Vector = npt.NDArray[np.float32]

_U0: Final = UNTRUSTED_INPUTS[0]
_U1: Final = UNTRUSTED_INPUTS[-1] + 1


class EstimatorInputError(GoatdError, ValueError):
    """An input vector the estimator refuses (wrong shape, NaN or infinite values); the hidden state is unchanged.

    A single NaN stepped into a recurrent network stays in its hidden state for good, so it is stopped here."""


def input_vector(x: npt.ArrayLike, out: Vector | None = None) -> Vector:
    """``x`` as a contiguous float32 vector of the 21 inputs, or :class:`EstimatorInputError`; written into
    ``out`` (float32, (21,)) where given, so that a stepper can keep one input buffer (``out`` may then hold part
    of a refused vector)."""
    v = np.asarray(x)
    if v.shape != (N_INPUTS,):
        raise EstimatorInputError(f"expected {N_INPUTS} inputs, got shape {v.shape}")
    if out is None:
        out = np.empty(N_INPUTS, dtype=np.float32)
    try:
        np.copyto(out, v, casting="same_kind")
    except TypeError as e:
        raise EstimatorInputError(f"inputs must be numbers, not {v.dtype}") from e
    if not np.isfinite(out).all():
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(out))]
        raise EstimatorInputError(f"non-finite input(s) at {bad}")
    return out


def _array(value: Any) -> Vector:
    # Tensors from a state dict: detach() first, since a tensor that requires grad refuses __array__.
    detach = getattr(value, "detach", None)
    if callable(detach):
        value = detach().cpu()
    return np.ascontiguousarray(np.asarray(value, dtype=np.float32))


def _sigmoid(v: Vector) -> Vector:
    # The tanh form cannot overflow, unlike 1 / (1 + exp(-v)) for large negative v.
    return cast(Vector, 0.5 + 0.5 * np.tanh(0.5 * v))


class NumpyNet:
    """One robot's estimator: ``step(x[21]) -> y[45]`` with the hidden state held inside, like the artefact."""

    def __init__(self, state: Mapping[str, Any], architecture: Mapping[str, object]) -> None:
        a = {k: _array(v) for k, v in state.items()}
        self.core = str(architecture.get("core", "gru"))
        self.gated = bool(architecture.get("gated", True))
        if self.core not in ("gru", "rnn"):
            raise ValueError(f"unknown core {self.core!r}")
        if a["inputs.mean"].shape != (N_INPUTS,) or a["outputs.mean"].shape != (N_OUTPUTS,):
            raise ValueError("the state dict does not have the contract's 21 inputs and 45 outputs")
        # The same stacking and folding as BeliefEncoder.forward_step (see policy.model), done once here;
        # weights transposed (x @ Wᵀ as x @ w) and contiguous for the vector-matrix products.
        self.in_scale = cast(Vector, 1 / a["inputs.std"])
        self.in_shift = -a["inputs.mean"] * self.in_scale
        w_ih, w_hh = a["core.rnn.weight_ih_l0"], a["core.rnn.weight_hh_l0"]
        b_ih, b_hh = a["core.rnn.bias_ih_l0"], a["core.rnn.bias_hh_l0"]
        self.hidden = n_h = w_hh.shape[1]
        if self.core == "rnn":
            w_core, b_core = np.concatenate([w_ih, w_hh], axis=1), b_ih + b_hh
        else:
            w_core = np.zeros((4 * n_h, N_INPUTS + n_h), dtype=np.float32)
            w_core[: 2 * n_h, :N_INPUTS], w_core[: 2 * n_h, N_INPUTS:] = w_ih[: 2 * n_h], w_hh[: 2 * n_h]
            w_core[2 * n_h : 3 * n_h, :N_INPUTS] = w_ih[2 * n_h :]
            w_core[3 * n_h :, N_INPUTS:] = w_hh[2 * n_h :]
            b_core = np.concatenate([b_ih[: 2 * n_h] + b_hh[: 2 * n_h], b_ih[2 * n_h :], b_hh[2 * n_h :]])
        self.w_core, self.b_core = self._t(w_core), b_core
        w_heads, b_heads = a["estimate.weight"], a["estimate.bias"]
        if self.gated:
            w_heads = np.concatenate([a["gate.linear.weight"], w_heads])
            b_heads = np.concatenate([a["gate.linear.bias"], b_heads])
        self.w_heads, self.b_heads = self._t(w_heads), b_heads
        self.w_cor, self.b_cor = self._t(a["correct.weight"]), a["correct.bias"]
        self.w_dec, self.b_dec = self._t(a["decoder.hidden.weight"]), a["decoder.hidden.bias"]
        out_std, out_mean = a["outputs.std"], a["outputs.mean"]
        self.w_out = self._t(a["decoder.out.weight"] * out_std[:, None])
        self.b_out = a["decoder.out.bias"] * out_std + out_mean
        self.h: Vector = np.zeros(self.hidden, dtype=np.float32)

    @staticmethod
    def _t(weight: Vector) -> Vector:
        return np.ascontiguousarray(weight.T, dtype=np.float32)

    @classmethod
    def from_model(cls, model: Any) -> NumpyNet:
        """From an eager :class:`policy.model.BeliefEncoder`."""
        return cls(model.state_dict(), model.config.to_dict())

    def reset(self) -> None:
        self.h = np.zeros(self.hidden, dtype=np.float32)

    def step(self, x: npt.ArrayLike) -> Vector:
        """Raw SI inputs (21,) → raw SI outputs (45,), float32; advances the hidden state."""
        xn = input_vector(x) * self.in_scale + self.in_shift
        h = self.h
        g = np.concatenate([xn, h]) @ self.w_core + self.b_core
        if self.core == "rnn":
            h = np.tanh(g)
        else:
            n_h = self.hidden
            rz = _sigmoid(g[: 2 * n_h])
            n = np.tanh(g[2 * n_h : 3 * n_h] + rz[:n_h] * g[3 * n_h :])
            h = n + rz[n_h:] * (h - n)
        self.h = h
        u: Vector = xn[_U0:_U1]
        heads = h @ self.w_heads + self.b_heads
        if self.gated:
            k = len(u)
            a, estimate, e_pre = _sigmoid(heads[:k]), heads[k : 2 * k], heads[2 * k :]
            u = cast(Vector, estimate + a * (u - estimate))
        else:
            e_pre = heads
        z = np.tanh(e_pre) * np.tanh(u @ self.w_cor + self.b_cor)
        inner = np.tanh(z @ self.w_dec + self.b_dec)
        return cast(Vector, inner @ self.w_out + self.b_out)
