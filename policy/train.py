"""Training the belief encoder on a dataset directory (``make train``), reproducibly, within a time budget.

The recipe is the paper's (§II-B, §III):

* inputs and outputs normalised with the statistics of the training split (valid rows only), stored in the
  model's buffers so the artefact normalises exactly as training did;
* augmentation to four times the data: each training run once as recorded and :attr:`TrainSettings.copies`
  times corrupted with Gaussian noise, sinusoids and time-consistent constant offsets on every input, plus, in a
  share of the copies, a tendon fault (one encoder stuck at its value, or offset, from a random time on, while
  the targets keep the true shape) so that the gate learns when not to believe the tendon lengths;
* loss Σ_k w_k (f(x)_k − y_k)² / (1 + |y_k|) over the 45 normalised outputs (paper eq. 1, whose w_k are all 1;
  ``goatd train --velocity-weight`` puts another weight on the six velocities), averaged over valid rows;
* truncated back-propagation through time over :attr:`TrainSettings.window` steps, the hidden state carried
  (detached) from one window to the next along each sequence, as the daemon carries it at run time;
  sequences are segments of :attr:`TrainSettings.segment` steps cut at random offsets each epoch, starting from
  the zero state the daemon starts from;
* a validation split of whole runs held out of the training split, early stopping on its loss, and a wall-clock
  budget, so ``make train`` ends in time on a 2-core machine; everything seeded.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import random
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Final, TextIO

import numpy as np
import numpy.typing as npt
import torch
from tqdm import tqdm  # type: ignore[import-untyped]

from goatd.base import contract
from policy.data.build import RunData
from policy.model import BeliefEncoder, EncoderConfig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TrainSettings:
    seed: int = 0
    gated: bool = True
    window: int = 50
    """Truncated BPTT length (steps at 20 Hz: 2.5 s)."""
    segment: int = 400
    """Steps per training sequence (20 s): eight windows with the hidden state carried."""
    batch: int = 32
    epochs: int = 80
    learning_rate: float = 3e-3
    patience: int = 10
    """Epochs without a better validation loss before stopping."""
    validation_fraction: float = 0.15
    copies: int = 3
    """Augmented copies per training run: with the original, four times the data."""
    noise_std: float = 0.05
    """In units of each input's standard deviation, as are the two below."""
    sinusoid_amplitude: float = 0.05
    offset_std: float = 0.05
    tendon_fault_share: float = 0.3
    velocity_weight: float = 1.0
    """Weight of the six velocity outputs' terms in the loss, the others weighing 1 (eq. 1: all 1). Eq. 1 lets the
    36 frame-point coordinates outweigh the two rates the PID closes on. 4 lowered round 0's held-out u_x error in
    every draw, but live its gain was smaller than the spread between training draws, and after a DAgger round it
    lost (README, "The velocity weight"), so the paper's 1 stays."""
    budget_s: float = 12 * 60.0
    threads: int = 2


@dataclass
class TrainResult:
    model: BeliefEncoder
    settings: TrainSettings
    epochs_run: int
    best_epoch: int
    best_validation_loss: float
    validation_frame_point_rmse_mm: float
    train_runs: list[str]
    validation_runs: list[str]
    wall_s: float
    history: list[dict[str, float]] = field(default_factory=list)


# --- data ---------------------------------------------------------------------------------------------------


FALLEN_GRAVITY_Z: Final = -0.5
"""Gravity's Z in the compliance-centric frame above this is a frame tipped more than 60° off upright: fallen over.
The frame's Z is the ring's normal, so every shape stands at −1 and the rolling sphere of make data's set stays
below −0.9 (its frame rocks, it does not turn over)."""
FALLEN_S: Final = 1.0
"""Tipped this long, the robot lies on its side or its back, not in a pose the estimator drives from."""


def fall_row(run: RunData) -> int | None:
    """The first row of the first stretch of :data:`FALLEN_S` in which the frame is tipped beyond 60°, or None."""
    tipped = run.target_valid & (
        np.nan_to_num(run.targets[:, contract.GRAVITY_SLICE][:, 2], nan=-1.0) > FALLEN_GRAVITY_Z
    )
    need = max(1, round(FALLEN_S * contract.RATE_HZ))
    run_length = 0
    for i, flag in enumerate(tipped):
        run_length = run_length + 1 if flag else 0
        if run_length >= need:
            return i - need + 1
    return None


def trainable(runs: Sequence[RunData]) -> tuple[list[RunData], list[RunData]]:
    """The runs fit to train on, and the runs left out: moving ones whose log and take could not be aligned, and
    those in which the robot fell over.

    A moving run whose alignment fell back to the clock prior has targets that may lie seconds away from its
    inputs (the clocks disagree by up to several seconds): a morph's shape, a knock's motion labelled on the wrong
    rows teaches the network that the sensors do not tell the state. A static run keeps its prior: its targets
    barely change over the offset. A run skipped here is trained on once a manual offset aligns it.

    A run in which the robot fell over (:func:`fall_row`) is left out whole, as a lab discards that session: from
    the fall on its targets are a robot on its side (gravity through the ring, 10 rad/s while it tumbles), tens of
    standard deviations out, and before it the robot was already on its way over. A DAgger rollout, driven by an
    estimator that is still learning, sometimes tips the robot (one of make train's twelve does). The reason is in
    the run's ``meta["left_out"]``.
    """
    kept: list[RunData] = []
    skipped: list[RunData] = []
    for run in runs:
        if not run.alignment.get("confident", True) and run.meta.get("kind") != "static":
            reason = f"moving, not aligned ({run.alignment.get('note')})"
        elif (fall := fall_row(run)) is not None:
            reason = f"the robot fell over at row {fall} (t = {run.times_s[fall] - run.times_s[0]:.1f} s)"
        else:
            kept.append(run)
            continue
        skipped.append(dataclasses.replace(run, meta={**run.meta, "left_out": reason}))
    return kept, skipped


def split_validation(runs: Sequence[RunData], fraction: float, seed: int) -> tuple[list[RunData], list[RunData]]:
    """Whole runs held out, at least one, drawn per scenario so that every kind of run is validated on."""
    rng = random.Random(seed)
    by_scenario: dict[str, list[RunData]] = {}
    for run in runs:
        by_scenario.setdefault(str(run.meta.get("scenario")), []).append(run)
    held: set[str] = set()
    for group in by_scenario.values():
        if len(group) >= 3:
            held.add(rng.choice(group).name)
    while len(held) < max(1, round(fraction * len(runs))) and len(held) < len(runs) - 1:
        held.add(rng.choice(list(runs)).name)
    return [r for r in runs if r.name not in held], [r for r in runs if r.name in held]


def statistics(runs: Sequence[RunData]) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Mean and standard deviation of inputs and outputs over the valid rows of ``runs``."""
    x = np.concatenate([r.inputs[r.mask] for r in runs])
    y = np.concatenate([r.targets[r.mask] for r in runs])
    return x.mean(axis=0), x.std(axis=0), y.mean(axis=0), y.std(axis=0)


def _filled(inputs: FloatArray) -> FloatArray:
    """Inputs with each missing value replaced by the channel's last valid one (0 before any): what a stepper that
    holds its last reading would see. Those rows are masked out of the loss anyway."""
    out = inputs.copy()
    for k in range(out.shape[1]):
        column = out[:, k]
        bad = ~np.isfinite(column)
        if bad.any():
            index = np.where(~bad, np.arange(len(column)), 0)
            np.maximum.accumulate(index, out=index)
            column[bad] = np.where(np.isfinite(column[index]), column[index], 0.0)[bad]
    return out


def augment(inputs: FloatArray, input_std: FloatArray, settings: TrainSettings, rng: np.random.Generator) -> FloatArray:
    """One corrupted copy of a run's inputs (raw SI units)."""
    n, k = inputs.shape
    t = np.arange(n) / contract.RATE_HZ
    x = inputs + rng.normal(0.0, settings.noise_std, (n, k)) * input_std
    frequency = rng.uniform(0.05, 2.0, k)
    phase = rng.uniform(0.0, 2.0 * math.pi, k)
    amplitude = rng.uniform(0.0, settings.sinusoid_amplitude, k) * input_std
    x += amplitude * np.sin(2.0 * math.pi * frequency * t[:, None] + phase)
    x += rng.normal(0.0, settings.offset_std, k) * input_std
    if rng.random() < settings.tendon_fault_share:
        tendon = contract.UNTRUSTED_INPUTS[int(rng.integers(len(contract.UNTRUSTED_INPUTS)))]
        start = int(rng.integers(0, max(1, n - 1)))
        if rng.random() < 0.5:
            x[start:, tendon] = x[start, tendon]  # the encoder sticks
        else:
            x[start:, tendon] += rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.5)  # the tendon slipped, metres
    return x


@dataclass
class _Sequence:
    x: FloatArray
    """Raw inputs (N, 21), missing values filled."""
    y: FloatArray
    """Targets (N, 45), NaN where invalid."""
    mask: npt.NDArray[np.bool_]


def sequences(runs: Sequence[RunData], settings: TrainSettings, rng: np.random.Generator) -> list[_Sequence]:
    _, input_std, _, _ = statistics(runs)
    out = []
    for run in runs:
        base = _filled(run.inputs)
        out.append(_Sequence(base, run.targets, run.mask))
        for _ in range(settings.copies):
            out.append(_Sequence(augment(base, input_std, settings, rng), run.targets, run.mask))
    return out


def _batches(
    seqs: Sequence[_Sequence], settings: TrainSettings, rng: np.random.Generator
) -> list[tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]]:
    """Segments of every sequence, cut from a random offset, grouped into batches (B, T, ·)."""
    length = settings.segment
    pieces = []
    for seq in seqs:
        n = seq.x.shape[0]
        if n < settings.window:
            continue
        start = int(rng.integers(0, min(length, n - settings.window + 1)))
        for begin in range(start, n - settings.window + 1, length):
            end = min(begin + length, n)
            end = begin + (end - begin) // settings.window * settings.window
            pieces.append((seq, begin, end))
    order = rng.permutation(len(pieces))
    batches = []
    for i in range(0, len(order), settings.batch):
        chosen = [pieces[j] for j in order[i : i + settings.batch]]
        steps = max(end - begin for _, begin, end in chosen)
        x = np.zeros((len(chosen), steps, contract.N_INPUTS))
        y = np.zeros((len(chosen), steps, contract.N_OUTPUTS))
        m = np.zeros((len(chosen), steps), dtype=bool)
        for b, (seq, begin, end) in enumerate(chosen):
            count = end - begin
            x[b, :count] = seq.x[begin:end]
            y[b, :count] = np.nan_to_num(seq.y[begin:end])
            m[b, :count] = seq.mask[begin:end]
        batches.append((x, y, m))
    return batches


# --- loss and training --------------------------------------------------------------------------------------


def paper_loss(
    prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Paper eq. 1 on normalised outputs: Σ_k w_k (ŷ_k − y_k)² / (1 + |y_k|), averaged over the valid rows;
    ``weights`` (45,) default to 1 (the paper's)."""
    terms = (prediction - target) ** 2 / (1.0 + target.abs())
    per_row = (terms if weights is None else terms * weights).sum(dim=-1)
    weight = mask.to(per_row.dtype)
    return (per_row * weight).sum() / weight.sum().clamp(min=1.0)


def _normalise(model: BeliefEncoder, values: FloatArray, which: str) -> torch.Tensor:
    norm = model.inputs if which == "inputs" else model.outputs
    tensor = torch.as_tensor(values, dtype=torch.float32)
    return (tensor - norm.mean) / norm.std


def output_weights(settings: TrainSettings) -> torch.Tensor:
    """(45,) the loss's weight per output: :attr:`TrainSettings.velocity_weight` on the linear and angular
    velocities, 1 elsewhere."""
    weights = torch.ones(contract.N_OUTPUTS)
    weights[contract.LINEAR_VELOCITY_SLICE] = settings.velocity_weight
    weights[contract.ANGULAR_VELOCITY_SLICE] = settings.velocity_weight
    return weights


def evaluate_loss(
    model: BeliefEncoder, runs: Sequence[RunData], weights: torch.Tensor | None = None
) -> tuple[float, float]:
    """Validation: each run whole from the zero state; (loss with ``weights``, frame-point RMSE in mm) over
    valid rows."""
    losses, row_counts, squared, count = [], [], 0.0, 0
    with torch.no_grad():
        for run in runs:
            x = _normalise(model, _filled(run.inputs), "inputs")[None]
            y = _normalise(model, np.nan_to_num(run.targets), "outputs")[None]
            m = torch.as_tensor(run.mask)[None]
            prediction, _ = model(x, None)
            losses.append(float(paper_loss(prediction, y, m, weights)))
            row_counts.append(float(m.sum()))
            raw = model.outputs.denormalise(prediction[0]).numpy()[run.mask][:, contract.FRAME_POINT_SLICE]
            truth = run.targets[run.mask][:, contract.FRAME_POINT_SLICE]
            error = (raw - truth).reshape(-1, 12, 3)
            squared += float((error**2).sum(axis=-1).sum())
            count += error.shape[0] * 12
    loss = float(np.average(losses, weights=row_counts)) if sum(row_counts) else math.nan
    return loss, 1000.0 * math.sqrt(squared / count) if count else math.nan


def train(
    runs: Sequence[RunData],
    settings: TrainSettings | None = None,
    *,
    progress: TextIO | None = None,
) -> TrainResult:
    """Train a belief encoder (or, with ``gated=False``, the ablation) on the training split's runs.

    With ``progress`` (say sys.stderr), one line per epoch is written there (losses, and ``*`` for a new best),
    and, only when it is a terminal, a bar of the epoch's batches that each line replaces.
    """
    s = settings or TrainSettings()
    started = time.monotonic()
    torch.manual_seed(s.seed)
    torch.set_num_threads(s.threads)
    rng = np.random.default_rng(s.seed)
    training, validation = split_validation(runs, s.validation_fraction, s.seed)
    model = BeliefEncoder(EncoderConfig(gated=s.gated))
    model.set_normalisation(*(torch.as_tensor(v, dtype=torch.float32) for v in statistics(training)))
    seqs = sequences(training, s, rng)
    optimiser = torch.optim.Adam(model.parameters(), lr=s.learning_rate)
    weights = output_weights(s)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimiser, factor=0.5, patience=max(1, s.patience // 3))
    best_loss, best_state, best_epoch, best_rmse = math.inf, copy.deepcopy(model.state_dict()), 0, math.nan
    history: list[dict[str, float]] = []
    epoch = 0
    for epoch in range(1, s.epochs + 1):
        model.train()
        batches = _batches(seqs, s, rng)
        total, rows = 0.0, 0.0
        bar = _epoch_bar(progress, epoch, s.epochs, len(batches))
        for x_raw, y_raw, m in batches:
            x = _normalise(model, x_raw.reshape(-1, contract.N_INPUTS), "inputs").reshape(x_raw.shape)
            y = _normalise(model, y_raw.reshape(-1, contract.N_OUTPUTS), "outputs").reshape(y_raw.shape)
            mask = torch.as_tensor(m)
            h = model.initial_state(x.shape[0])
            for begin in range(0, x.shape[1], s.window):
                window = slice(begin, begin + s.window)
                if not mask[:, window].any():
                    h = h.detach()
                    continue
                prediction, h = model(x[:, window], h)
                loss = paper_loss(prediction, y[:, window], mask[:, window], weights)
                optimiser.zero_grad()
                loss.backward()  # type: ignore[no-untyped-call]
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                optimiser.step()
                h = h.detach()
                weight = float(mask[:, window].sum())
                total, rows = total + float(loss.detach()) * weight, rows + weight
            bar.set_postfix_str(f"loss {total / max(rows, 1.0):.4f}", refresh=False)
            bar.update(1)
        bar.close()
        model.eval()
        val_loss, val_rmse = evaluate_loss(model, validation, weights)
        scheduler.step(val_loss)
        history.append({"epoch": epoch, "train_loss": total / max(rows, 1.0), "val_loss": val_loss, "val_mm": val_rmse})
        improved = val_loss < best_loss
        if improved:
            best_loss, best_state, best_epoch, best_rmse = val_loss, copy.deepcopy(model.state_dict()), epoch, val_rmse
        if progress is not None:
            mark = " *" if improved else ""
            progress.write(
                f"epoch {epoch:3d}: train {history[-1]['train_loss']:.4f}  val {val_loss:.4f}  "
                f"frame points {val_rmse:5.1f} mm{mark}\n"
            )
            progress.flush()
        if epoch - best_epoch >= s.patience:
            break
        elapsed = time.monotonic() - started
        if elapsed + elapsed / epoch > s.budget_s:
            if progress is not None:
                progress.write(f"stopping: the next epoch would pass the {s.budget_s:.0f} s budget\n")
                progress.flush()
            break
    model.load_state_dict(best_state)
    model.eval()
    return TrainResult(
        model=model,
        settings=s,
        epochs_run=epoch,
        best_epoch=best_epoch,
        best_validation_loss=best_loss,
        validation_frame_point_rmse_mm=best_rmse,
        train_runs=[r.name for r in training],
        validation_runs=[r.name for r in validation],
        wall_s=time.monotonic() - started,
        history=history,
    )


def _epoch_bar(stream: TextIO | None, epoch: int, epochs: int, batches: int) -> Any:
    """A tqdm bar over one epoch's batches on ``stream``, cleared when closed; a silent one unless it is a terminal
    (a log or a pipe gets the epoch lines alone, not a carriage-return animation)."""
    shown = stream is not None and stream.isatty()
    return tqdm(
        total=batches, desc=f"epoch {epoch:3d}/{epochs}", unit="batch", file=stream, leave=False, disable=not shown
    )


def summary(result: TrainResult) -> dict[str, Any]:
    """What goes into the artefact's metadata about its training."""
    return {
        "settings": asdict(result.settings),
        "epochs_run": result.epochs_run,
        "best_epoch": result.best_epoch,
        "best_validation_loss": result.best_validation_loss,
        "validation_frame_point_rmse_mm": result.validation_frame_point_rmse_mm,
        "train_runs": len(result.train_runs),
        "validation_runs": result.validation_runs,
        "wall_s": round(result.wall_s, 1),
    }
