"""The trainer: the paper's loss, augmentation that corrupts only what it should, validation runs held out per
scenario, and a short training that learns a synthetic mapping and exports a loadable artefact."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from goatd.base import contract
from policy import export
from policy.data.build import RunData
from policy.train import (
    TrainSettings,
    augment,
    output_weights,
    paper_loss,
    split_validation,
    statistics,
    train,
    trainable,
)

pytestmark = pytest.mark.timeout(120)


def _run(name: str, scenario: str, seed: int, n: int = 600) -> RunData:
    """A synthetic run whose targets are a smooth function of its inputs (stationary, slowly varying)."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, contract.N_INPUTS))
    for t in range(1, n):
        x[t] = 0.9 * x[t - 1] + rng.normal(0.0, 0.3, contract.N_INPUTS)
    mixing = np.random.default_rng(0).normal(0.0, 0.3, (contract.N_INPUTS, contract.N_OUTPUTS))
    y = np.tanh(x @ mixing)
    mask = np.ones(n, dtype=bool)
    mask[:5] = False
    y[:5] = np.nan
    return RunData(
        name=name,
        split="train",
        times_s=np.arange(n) * 0.05,
        seq=np.arange(n),
        inputs=x,
        targets=y,
        input_valid=np.ones(n, dtype=bool),
        target_valid=mask,
        meta={"scenario": scenario},
    )


def test_paper_loss_weights_each_error_by_one_plus_the_target() -> None:
    prediction = torch.tensor([[[1.0, 0.0], [3.0, 0.0]]])
    target = torch.tensor([[[0.0, 1.0], [1.0, 0.0]]])
    mask = torch.tensor([[True, False]])
    # Only the first row counts: (1 - 0)² / 1 + (0 - 1)² / 2.
    assert float(paper_loss(prediction, target, mask)) == pytest.approx(1.5)
    # Weighted: 3 · 1 + 0.5 · 0.5.
    assert float(paper_loss(prediction, target, mask, torch.tensor([3.0, 0.5]))) == pytest.approx(3.25)


def test_the_velocity_weight_falls_on_the_six_velocities_only() -> None:
    weights = output_weights(dataclasses.replace(TrainSettings(), velocity_weight=4.0))
    velocities = list(range(contract.LINEAR_VELOCITY_SLICE.start, contract.ANGULAR_VELOCITY_SLICE.stop))
    assert weights.shape == (contract.N_OUTPUTS,) and velocities == list(range(36, 42))
    assert all(float(w) == (4.0 if k in velocities else 1.0) for k, w in enumerate(weights))
    assert TrainSettings().velocity_weight == 1.0, "the default is eq. 1's, so make train's recipe is the paper's"


@pytest.mark.parametrize("weight", ["0", "-1", "nan"])
def test_goatd_train_refuses_a_velocity_weight_that_is_not_positive(
    weight: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from goatd.commands import train as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    assert command.run(parser.parse_args(["--data", str(tmp_path), "--velocity-weight", weight])) == 2
    assert "--velocity-weight must be positive" in capsys.readouterr().err


def test_augmentation_keeps_time_consistent_offsets_and_faults_only_tendons() -> None:
    base = _run("r", "s", 1).inputs
    std = base.std(axis=0)
    settings = dataclasses.replace(TrainSettings(), tendon_fault_share=1.0, noise_std=0.0, sinusoid_amplitude=0.0)
    copy = augment(base, std, settings, np.random.default_rng(3))
    difference = copy - base
    others = [k for k in range(contract.N_INPUTS) if k not in contract.UNTRUSTED_INPUTS]
    # With noise and sinusoids off, what is left on the trusted inputs is one constant offset per channel.
    assert np.allclose(difference[:, others], difference[0, others])
    tendons = difference[:, list(contract.UNTRUSTED_INPUTS)]
    assert not np.allclose(tendons, tendons[0]), "a tendon fault starts part-way and changes the tendon input"


def test_validation_holds_out_whole_runs_of_every_repeated_scenario() -> None:
    runs = [_run(f"{s}_{i}", s, i) for s in ("a", "b") for i in range(4)] + [_run("c_0", "c", 9)]
    training, validation = split_validation(runs, 0.15, seed=0)
    assert {r.meta["scenario"] for r in validation} >= {"a", "b"}
    assert not {r.name for r in training} & {r.name for r in validation}
    assert len(training) + len(validation) == len(runs)


def test_a_moving_run_that_could_not_be_aligned_is_left_out_of_training_and_a_still_one_kept() -> None:
    def run(name: str, kind: str, confident: bool) -> RunData:
        r = _run(name, name, 1, n=20)
        r.meta.update(kind=kind, alignment={"confident": confident, "method": "xcorr" if confident else "prior"})
        return r

    runs = [run("moving_ok", "dynamic", True), run("moving_lost", "dynamic", False), run("still", "static", False)]
    kept, skipped = trainable(runs)
    assert [r.name for r in kept] == ["moving_ok", "still"]
    assert [r.name for r in skipped] == ["moving_lost"] and "not aligned" in skipped[0].meta["left_out"]


def test_a_run_in_which_the_robot_fell_over_is_left_out_and_a_brief_tumble_kept() -> None:
    upright, fallen, brief = _run("upright", "a", 1, n=200), _run("fallen", "a", 2, n=200), _run("brief", "a", 3, n=200)
    for r in (upright, fallen, brief):
        r.targets[:, contract.GRAVITY_SLICE] = (0.0, 0.0, -1.0)
    fallen.targets[120:, contract.GRAVITY_SLICE] = (0.0, 1.0, 0.0)  # on its side from row 120 on
    brief.targets[50:60, contract.GRAVITY_SLICE] = (0.0, 0.0, 1.0)  # 0.5 s upside down (a tumble), then upright
    kept, skipped = trainable([upright, fallen, brief])
    assert [r.name for r in kept] == ["upright", "brief"]
    assert [r.name for r in skipped] == ["fallen"] and "fell over at row 120" in skipped[0].meta["left_out"]
    assert "left_out" not in fallen.meta, "the run given is not changed"


def test_short_training_learns_and_exports_an_artefact_that_steps_like_the_model(tmp_path: Path) -> None:
    runs = [_run(f"s_{i}", "s", i) for i in range(6)]
    settings = TrainSettings(epochs=8, patience=8, batch=4, segment=100, copies=1, budget_s=90.0)
    result = train(runs, settings)
    first, last = result.history[0]["val_loss"], result.best_validation_loss
    assert last < 0.7 * first
    mean, std, _, _ = statistics([r for r in runs if r.name in result.train_runs])
    assert np.allclose(result.model.inputs.mean.numpy(), mean, atol=1e-5)
    path = tmp_path / "estimator.pt"
    export.export(result.model, path, {"training": {"epochs": result.epochs_run}})
    loaded = export.load(path)
    h = result.model.initial_state()
    with torch.no_grad():
        for row in runs[0].inputs[:50]:
            y_model, h = result.model.forward_step(torch.as_tensor(row, dtype=torch.float32), h)
            assert np.allclose(loaded.step(row), y_model.numpy(), atol=1e-5)
    del std
