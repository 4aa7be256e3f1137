"""Per-step latency of the state estimator, one thread: the loaded artefact next to the eager model and the numpy
floor (policy/numpy_net.py), interleaved in blocks so machine load falls on all alike. Target: artefact median
at most 1.5× numpy. The artefact twice: as ``load`` runs it (Static Runtime where torch has it) and under the
graph interpreter, the two runtimes of policy/export.py. An untrained network of the shipped architecture (fixed
seed): the latency does not depend on the weights. Each step includes the input check and the numpy ↔ tensor
conversions the daemon pays. benchmarks/tick.py measures the same step inside the daemon's tick.
On a shared machine the p99 is the scheduler's: a step preempted by another process waits out its time slice
(~4 ms), and the longer a step, the more of them are hit.

``run()`` returns one row per implementation; ``python -m benchmarks.policy`` prints them as a Markdown table.
"""

from __future__ import annotations

import random
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from goatd.base.contract import N_INPUTS, N_OUTPUTS
from policy.export import export, load
from policy.model import BeliefEncoder, EncoderConfig
from policy.numpy_net import NumpyNet, input_vector

SEED = 0
ROUNDS = 40
BLOCK = 250
"""Steps per implementation per round: long enough to amortise the switch, short enough to interleave."""
WARMUP = 500
N_DISTINCT_INPUTS = 1000

Step = Callable[[npt.NDArray[np.float64]], object]


def _network() -> BeliefEncoder:
    torch.manual_seed(SEED)
    net = BeliefEncoder(EncoderConfig())
    rng = np.random.default_rng(SEED)
    net.set_normalisation(
        rng.normal(size=N_INPUTS), rng.uniform(0.5, 2.0, N_INPUTS), rng.normal(size=N_OUTPUTS), rng.uniform(0.1, 1, 45)
    )
    return net.eval().requires_grad_(False)


def _eager_step(net: BeliefEncoder) -> Step:
    state = {"h": net.initial_state()}

    def step(x: npt.NDArray[np.float64]) -> object:
        with torch.no_grad():
            y, state["h"] = net.forward_step(torch.from_numpy(input_vector(x)), state["h"])
        return y.numpy()

    return step


def _time_interleaved(steps: dict[str, Step], inputs: list[npt.NDArray[np.float64]]) -> dict[str, list[int]]:
    clock = time.perf_counter_ns
    samples: dict[str, list[int]] = {name: [] for name in steps}
    for step in steps.values():
        for i in range(WARMUP):
            step(inputs[i % len(inputs)])
    order = list(steps)
    shuffle = random.Random(SEED)
    for _ in range(ROUNDS):
        shuffle.shuffle(order)
        for name in order:
            step, out = steps[name], samples[name]
            for i in range(BLOCK):
                x = inputs[i % len(inputs)]
                t0 = clock()
                step(x)
                out.append(clock() - t0)
    return samples


def _stats(samples_ns: list[int]) -> tuple[float, float]:
    ordered = sorted(samples_ns)
    return ordered[len(ordered) // 2] / 1000, ordered[int(len(ordered) * 0.99)] / 1000


def run() -> list[dict[str, object]]:
    net = _network()
    rng = np.random.default_rng(SEED + 1)
    mean, std = net.inputs.mean.numpy(), net.inputs.std.numpy()
    inputs = [mean + std * rng.normal(size=N_INPUTS) for _ in range(N_DISTINCT_INPUTS)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "estimator.pt"
        export(net, path, {"benchmark": "untrained"})
        artefact = load(path, threads=1)
        interpreted = load(path, threads=1, runtime="interpreter")
    numpy_net = NumpyNet.from_model(net)
    steps: dict[str, Step] = {
        f"artefact (TorchScript, loaded: {artefact.runtime})": artefact.step,
        "artefact, graph interpreter": interpreted.step,
        "eager BeliefEncoder.forward_step": _eager_step(net),
        "numpy float32 (the floor)": numpy_net.step,
    }
    samples = _time_interleaved(steps, inputs)
    floor_median, _ = _stats(samples["numpy float32 (the floor)"])
    rows: list[dict[str, object]] = []
    for name, values in samples.items():
        median_us, p99_us = _stats(values)
        rows.append(
            {
                "estimator step": name,
                "median_us": round(median_us, 1),
                "p99_us": round(p99_us, 1),
                "n": len(values),
                "median / numpy": f"{median_us / floor_median:.2f}×",
            }
        )
    rows.append(
        {
            "estimator step": f"(torch {torch.__version__}, {torch.get_num_threads()} thread, {net.config.core} core)",
            "median_us": "",
            "p99_us": "",
            "n": "",
            "median / numpy": "target ≤ 1.50×",
        }
    )
    return rows


if __name__ == "__main__":
    from benchmarks.__main__ import table

    print(table(run()))
