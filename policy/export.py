"""The estimator artefact: the one module that knows its file format.

Format 1 is a TorchScript file made by ``torch.jit.trace`` of :meth:`BeliefEncoder.forward_step` for one sample,
signature ``(x[21], h[H]) -> (y[45], h'[H])`` in SI units, the normalisation statistics inside as buffers, and
a JSON metadata entry (``goatd/meta.json``) holding the format version, the architecture, the contract tables of
:mod:`goatd.base.contract` and whatever the caller adds (dataset hash, git revision, metrics). Everything else in
goatd goes through :func:`export` and :func:`load`, so replacing TorchScript (deprecated upstream since torch
2.11) by another format is a change to this file alone. The trace records the unbatched path: the artefact steps
one robot, never a batch. :func:`load` freezes a copy for stepping (weights inlined, the model's weight-only
arithmetic folded) and keeps the file's module for :meth:`LoadedEstimator.state_dict`.

TorchScript's DeprecationWarnings are silenced around the calls here and nowhere else, matched by their message,
so any other deprecation still shows; ``tests/test_policy_export.py`` notices when torch changes its wording.

Threads: :func:`load` sets torch's intra-op thread count (process-wide, default 1). For a single 21-vector step,
waking a thread pool costs more than the arithmetic; goatd does no other torch work in the daemon's process.

Runtime: the frozen graph is stepped by TorchScript's Static Runtime where this torch has it, else by the graph
interpreter (``load(runtime=...)`` chooses; ``LoadedEstimator.runtime`` says which runs). A 32-unit step is
about 20 operations and their arithmetic is nothing: the interpreter's dispatch per operation (autograd and
view-tracking keys, a fresh output tensor each) is the cost, about 2 µs each on a 2-core EPYC VM, 1.8× the numpy
twin; Static Runtime calls each operation's out-variant kernel directly into buffers it plans once and reuses,
and steps the same graph at the numpy twin's speed (``make bench``: benchmarks/policy.py). Both run the same
frozen graph; :func:`load` steps them side by side on a check vector and refuses the faster one if they differ.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Final, cast

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from goatd.base import contract as tables
from goatd.base.errors import GoatdError
from policy.model import BeliefEncoder, EncoderConfig
from policy.numpy_net import input_vector

FORMAT: Final = "goatd.estimator.torchscript"
FORMAT_VERSION: Final = 1
META_ENTRY: Final = "goatd/meta.json"
RESERVED_KEYS: Final = frozenset({"format", "format_version", "architecture", "contract", "torch_version"})
WARMUP_STEPS: Final = 3
"""The first traced calls are slow (profiling, then optimising the graph: ~30 ms, ~3 ms, ~0.1 ms)."""
EXPORT_CHECK_STEPS: Final = 20
EXPORT_TOLERANCE: Final = 1e-5
RUNTIMES: Final = ("auto", "static", "interpreter")
"""``load``'s choices: Static Runtime where available (auto), Static Runtime or an error (static), the graph
interpreter (interpreter: the reference, and what a torch without Static Runtime gets from auto)."""


Vector = npt.NDArray[np.float32]
"""Module-level: a subscripted alias built inside ``step`` would cost more than the step's arithmetic (~4 µs)."""
StepFunction = Callable[[Tensor, Tensor], tuple[Tensor, Tensor]]
"""The frozen graph's ``(x[21], h[H]) -> (y[45], h'[H])``, whichever runtime steps it."""

# torch.jit.trace and torch.jit.load carry no annotations; typed once here for mypy --strict.
_jit_trace = cast(Callable[..., Any], torch.jit.trace)
_jit_load = cast(Callable[..., torch.jit.ScriptModule], torch.jit.load)


class ArtefactError(GoatdError):
    """An estimator file is missing, unreadable, corrupt or not an estimator this build can use."""


class ContractMismatchError(ArtefactError):
    """An estimator file whose input/output tables differ from this build's :mod:`goatd.base.contract`."""

    def __init__(self, path: str, differences: list[str]) -> None:
        self.differences = list(differences)
        super().__init__(f"{path}: the estimator's contract differs from this build's:\n" + "\n".join(differences))


def contract() -> dict[str, object]:
    """The tables of :mod:`goatd.base.contract` as JSON values: what an artefact must have been trained on."""
    return {
        "inputs": [list(entry) for entry in tables.INPUTS],
        "outputs": [list(entry) for entry in tables.OUTPUTS],
        "untrusted_inputs": list(tables.UNTRUSTED_INPUTS),
        "frame_points": list(tables.FRAME_POINTS),
        "key_points": list(tables.KEY_POINTS),
        "width_left_points": list(tables.WIDTH_LEFT_POINTS),
        "width_right_points": list(tables.WIDTH_RIGHT_POINTS),
        "rate_hz": tables.RATE_HZ,
    }


@contextlib.contextmanager
def _torchscript_deprecation_silenced() -> Iterator[None]:
    # Deliberate: this module is TorchScript's one user (the design's format for the artefact); torch warns on every
    # trace/save/load ("`torch.jit.trace` is deprecated. Please switch to ..."). Only that message is filtered,
    # only for the duration of the call (catch_warnings restores the filters; not thread-safe, so call export
    # and load from one thread, as the daemon does at start-up).
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.\w+` is deprecated", category=DeprecationWarning)
        yield


class _Step(nn.Module):
    """What is traced: the model's step as ``forward``, the signature other runtimes expect."""

    def __init__(self, net: BeliefEncoder) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        return self.net.forward_step(x, h)


def export(model: BeliefEncoder, path: str | os.PathLike[str], metadata: Mapping[str, object]) -> dict[str, object]:
    """Write ``model`` as a single-sample step artefact at ``path`` (atomically); returns the metadata written.

    ``metadata`` is the caller's (suggested: ``dataset_sha256``, ``git_revision``, ``metrics``); it must be JSON
    (no NaN) and must not use the keys this module writes (:data:`RESERVED_KEYS`).
    """
    clash = RESERVED_KEYS & set(metadata)
    if clash:
        raise ValueError(f"metadata keys reserved for the artefact format: {sorted(clash)}")
    net = copy.deepcopy(model).cpu().float().eval().requires_grad_(False)
    meta: dict[str, object] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "architecture": net.config.to_dict(),
        "contract": contract(),
        "torch_version": torch.__version__,
        **metadata,
    }
    try:
        meta_json = json.dumps(meta, indent=1, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"metadata is not plain JSON: {e}") from e

    step = _Step(net)
    example = (net.inputs.mean.clone(), net.initial_state())
    with torch.no_grad(), _torchscript_deprecation_silenced():
        traced = _jit_trace(step, example)
    _check_traced(net, traced)

    _save_atomically(traced, Path(path), meta_json)
    return cast(dict[str, object], json.loads(meta_json))


def _save_atomically(module: Any, target: Path, meta_json: str) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    # Written beside the target and renamed over it, so a daemon never finds half a file.
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    # mkstemp makes it private; the artefact is read by the service's own user and committed to the repo.
    os.chmod(tmp_name, 0o644)
    try:
        with _torchscript_deprecation_silenced():
            torch.jit.save(module, tmp_name, _extra_files={META_ENTRY: meta_json})
        os.replace(tmp_name, target)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def _check_traced(net: BeliefEncoder, traced: Any) -> None:
    # A trace records one path through Python; stepping both side by side catches a branch it froze wrongly.
    error = _largest_difference(net.forward_step, traced, net.initial_state(), net.inputs.mean, net.inputs.std)
    if not error <= EXPORT_TOLERANCE:
        raise ArtefactError(f"the traced step differs from the eager model by {error:.3g}")


def _largest_difference(
    first: StepFunction, second: StepFunction, h0: Tensor, mean: Tensor | float = 0.0, std: Tensor | float = 1.0
) -> float:
    """The largest difference in y or h' between two steppers run side by side for EXPORT_CHECK_STEPS steps, each
    carrying its own hidden state from ``h0``, on seeded inputs ``mean + std · N(0, 1)``."""
    generator = torch.Generator().manual_seed(0)
    h_first = h_second = h0
    error = 0.0
    with torch.no_grad():
        for _ in range(EXPORT_CHECK_STEPS):
            x = mean + std * torch.randn(tables.N_INPUTS, generator=generator)
            y_first, h_first = first(x, h_first)
            y_second, h_second = second(x, h_second)
            step_error = float(torch.maximum((y_first - y_second).abs().max(), (h_first - h_second).abs().max()))
            if not step_error <= error:  # NaN included: it is returned as the difference
                error = step_error
                if math.isnan(error):
                    break
    return error


class LoadedEstimator:
    """One robot's estimator from an artefact: ``step(x[21]) -> y[45]``, the hidden state held inside."""

    def __init__(
        self,
        module: torch.jit.ScriptModule,
        step: StepFunction,
        runtime: str,
        metadata: dict[str, object],
        path: str,
    ) -> None:
        self.path = path
        self.metadata = metadata
        """The file's metadata (architecture, contract, the exporter's keys); do not modify."""
        self.config = EncoderConfig.from_dict(cast(Mapping[str, object], metadata["architecture"]))
        self.runtime = runtime
        """What steps the frozen graph: ``static`` (TorchScript's Static Runtime) or ``interpreter``."""
        self._module = module
        self._forward = step
        self._h = torch.zeros(self.config.hidden)
        # One input tensor, written in place through its numpy view: no tensor made per step (the graph's
        # outputs never alias it, so a caller's earlier y stays as it was).
        self._x = torch.zeros(tables.N_INPUTS)
        self._x_view: Vector = self._x.numpy()

    def reset(self) -> None:
        """Back to the initial (zero) hidden state: a new run, or after the robot was off for a while."""
        self._h = torch.zeros(self.config.hidden)

    @property
    def hidden_state(self) -> Vector:
        return cast(Vector, self._h.numpy().copy())

    def step(self, x: npt.ArrayLike) -> Vector:
        """Raw SI inputs (21,) in :data:`goatd.base.tables.INPUTS` order → outputs (45,) in ``OUTPUTS`` order,
        float32. Raises :class:`policy.numpy_net.EstimatorInputError` (state unchanged) on a bad vector."""
        input_vector(x, self._x_view)
        y, self._h = self._forward(self._x, self._h)
        return cast(Vector, y.numpy())

    def state_dict(self) -> dict[str, Vector]:
        """The weights and normalisation buffers under :class:`BeliefEncoder`'s names (for :mod:`numpy_net`)."""
        return {
            name.removeprefix("net."): cast(Vector, value.detach().numpy().copy())
            for name, value in self._module.state_dict().items()
        }


def load(path: str | os.PathLike[str], *, threads: int | None = 1, runtime: str = "auto") -> LoadedEstimator:
    """Open, validate and warm up an artefact. ``threads``: torch's intra-op thread count to set (process-wide;
    None leaves it); ``runtime``: one of :data:`RUNTIMES` (module docstring). Raises :class:`ArtefactError` (or
    :class:`ContractMismatchError`) for a file goatd must not run."""
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {RUNTIMES}, not {runtime!r}")
    name = os.fspath(path)
    if not Path(name).is_file():
        raise ArtefactError(f"{name}: no estimator file there")
    if threads is not None:
        torch.set_num_threads(threads)
    module, metadata = _open(name)
    module.eval()
    for parameter in module.parameters():
        parameter.requires_grad_(False)
    try:
        with _torchscript_deprecation_silenced():
            frozen = torch.jit.freeze(module)
    except RuntimeError as e:
        raise ArtefactError(f"{name}: the step cannot be frozen: {str(e).splitlines()[0]}") from e
    # Calling forward directly skips nn.Module.__call__'s hook dispatch.
    step, chosen = cast(StepFunction, frozen.forward), "interpreter"
    if runtime != "interpreter":
        hidden = EncoderConfig.from_dict(cast(Mapping[str, object], metadata["architecture"])).hidden
        static, why_not = _static_runtime(frozen, step, hidden)
        if static is not None:
            step, chosen = static, "static"
        elif runtime == "static":
            raise ArtefactError(f"{name}: Static Runtime cannot step it: {why_not}")
    estimator = LoadedEstimator(module, step, chosen, metadata, name)
    _warm_up(estimator)
    return estimator


def _static_runtime(
    frozen: torch.jit.ScriptModule, reference: StepFunction, hidden: int
) -> tuple[StepFunction | None, str]:
    """The frozen graph under Static Runtime, or None and why not: this torch lacks it, it refuses the graph, or
    it steps differently from the interpreter (its kernels are other code than the dispatcher's)."""
    make = getattr(torch._C, "_jit_to_static_module", None)
    if make is None:
        return None, f"torch {torch.__version__} has no Static Runtime"
    try:
        static = cast(StepFunction, make(frozen._c))
        error = _largest_difference(static, reference, torch.zeros(hidden))
    except RuntimeError as e:
        return None, str(e).splitlines()[0]
    if not error <= EXPORT_TOLERANCE:
        return None, f"its step differs from the interpreter's by {error:.3g}"
    return static, ""


def update_metadata(path: str | os.PathLike[str], updates: Mapping[str, object]) -> dict[str, object]:
    """Merge ``updates`` into an artefact's metadata (e.g. the evaluation's metrics, known only after training),
    rewriting the file atomically; the network is untouched. Returns the new metadata."""
    name = os.fspath(path)
    clash = RESERVED_KEYS & set(updates)
    if clash:
        raise ValueError(f"metadata keys reserved for the artefact format: {sorted(clash)}")
    module, metadata = _open(name)
    before = json.dumps(metadata, indent=1, allow_nan=False)
    metadata |= dict(updates)
    try:
        meta_json = json.dumps(metadata, indent=1, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"metadata is not plain JSON: {e}") from e
    if meta_json != before:
        # Rewritten only on a change: a TorchScript archive names its folder after the temporary file, so an
        # identical rewrite would still change the bytes (and churn a committed artefact).
        _save_atomically(module, Path(name), meta_json)
    return cast(dict[str, object], json.loads(meta_json))


def _open(name: str) -> tuple[torch.jit.ScriptModule, dict[str, object]]:
    """The file's TorchScript module and its validated metadata."""
    extra: dict[str, Any] = {META_ENTRY: ""}
    try:
        with _torchscript_deprecation_silenced():
            module = _jit_load(name, map_location="cpu", _extra_files=extra)
    except RuntimeError as e:
        raise ArtefactError(f"{name}: not a readable TorchScript file ({str(e).splitlines()[0]})") from e
    return module, _read_metadata(name, extra[META_ENTRY])


def _read_metadata(name: str, raw: bytes | str) -> dict[str, object]:
    if not raw:
        raise ArtefactError(f"{name}: no {META_ENTRY} in the file: not a goatd estimator")
    try:
        metadata = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ArtefactError(f"{name}: {META_ENTRY} is not JSON ({e})") from e
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        raise ArtefactError(f"{name}: not a {FORMAT} file")
    version = metadata.get("format_version")
    if version != FORMAT_VERSION:
        raise ArtefactError(f"{name}: format version {version!r}, this build reads {FORMAT_VERSION}")
    differences = _contract_differences(metadata.get("contract"), contract())
    if differences:
        raise ContractMismatchError(name, differences)
    architecture = metadata.get("architecture")
    try:
        EncoderConfig.from_dict(architecture if isinstance(architecture, dict) else {"?": architecture})
    except ValueError as e:
        raise ArtefactError(f"{name}: bad architecture in metadata: {e}") from e
    return metadata


def _contract_differences(found: object, expected: dict[str, object]) -> list[str]:
    if not isinstance(found, dict):
        return ["no contract tables in the metadata"]
    differences = []
    for key in sorted(set(found) | set(expected)):
        if key not in found:
            differences.append(f"{key}: missing from the file")
        elif key not in expected:
            differences.append(f"{key}: unknown to this build")
        elif found[key] != expected[key]:
            differences.append(f"{key}: {_first_difference(found[key], expected[key])}")
    return differences


def _first_difference(found: object, expected: object) -> str:
    if isinstance(found, list) and isinstance(expected, list):
        for i, (f, e) in enumerate(zip(found, expected, strict=False)):
            if f != e:
                return f"at {i}: file has {f!r}, this build {e!r}"
        return f"file has {len(found)} entries, this build {len(expected)}"
    return f"file has {found!r}, this build {expected!r}"


def _warm_up(estimator: LoadedEstimator) -> None:
    # Also a check that the graph is the step it claims to be: shapes and finite values.
    x = np.zeros(tables.N_INPUTS, dtype=np.float32)
    try:
        for _ in range(WARMUP_STEPS):
            y = estimator.step(x)
    except RuntimeError as e:
        raise ArtefactError(f"{estimator.path}: the step does not run: {str(e).splitlines()[0]}") from e
    h = estimator.hidden_state
    if y.shape != (tables.N_OUTPUTS,) or h.shape != (estimator.config.hidden,):
        raise ArtefactError(f"{estimator.path}: the step returns shapes {y.shape} and {h.shape}")
    if not (np.isfinite(y).all() and np.isfinite(h).all()):
        raise ArtefactError(f"{estimator.path}: the step returns non-finite values")
    estimator.reset()


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "ArtefactError",
    "ContractMismatchError",
    "LoadedEstimator",
    "contract",
    "export",
    "load",
]
