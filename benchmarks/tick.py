"""The tick's own work in one process, stage by stage, and the estimator's step inside it: no bus, no Zenoh, no
sleeping, so what is left is what the daemon's Python costs per tick. One :class:`Controller` as ``goatd run``
builds it (the shipped estimator, the default config) is fed made-up readings of a robot driving and turning
(smooth sinusoids, a fresh IMU sample every tick), and each tick is followed by encoding its two messages as they
are published (``goatd.daemon.telemetry.dumps``). Three estimators take turns in blocks of ticks, so machine
load falls on all alike: the artefact as ``load`` runs it, the same artefact under the graph interpreter, and the
numpy twin (policy/numpy_net.py), whose step is the floor. Their ``policy`` medians side by side are the "in the
loop" ratio of the target (≤ 1.5×): the step with the rest of a tick's Python between two calls, which evicts
what a back-to-back loop keeps in the caches. Stages: ``policy`` (the network's step), ``control`` (the rest of
Controller.step: safety, the sensors record and the inputs, gyro correction, width, PID, mixing, the state
message), ``encode`` (both messages to JSON). Beside them, on the same tick's data, what the tick did before:
both messages through Python's json and goatd's walk (``jsonsafe.dumps``, what logs still use), and the inputs
through the record and the training pipeline's array functions (``inputs_from_record``) against
:class:`InputVector`.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.interfaces import ImuSample, MotorSample, WheelState, WinchState
from goatd.base import jsonsafe
from goatd.daemon import config as daemon_config
from goatd.daemon.controller import Controller
from goatd.daemon.inputs import InputVector, inputs_from_record
from goatd.daemon.telemetry import dumps
from policy.export import LoadedEstimator, load
from policy.numpy_net import NumpyNet

ARTEFACT = Path(__file__).resolve().parent.parent / "policy" / "goat_estimator.pt"
RATE_HZ = 100.0
ROUNDS = 30
BLOCK = 200
"""Ticks per estimator per round."""
WARMUP = 300
SEED = 0


class _Twin:
    """The numpy twin with the artefact's metadata, as goatd.daemon.estimate.Estimator asks."""

    def __init__(self, artefact: LoadedEstimator) -> None:
        self.net = NumpyNet(artefact.state_dict(), artefact.config.to_dict())
        self.metadata = artefact.metadata

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        return self.net.step(x)

    def reset(self) -> None:
        self.net.reset()


def _readings(k: int, period_s: float) -> tuple[MotorSample, ImuSample]:
    t = k * period_s
    lin, yaw = 0.2 * math.sin(0.5 * t), 0.6 * math.sin(0.3 * t)
    sides = (lin - 0.25 * yaw, lin + 0.25 * yaw)
    wheels = tuple(WheelState(sides[i // 2] * (1.0 + 0.01 * i), 0.2 + 0.01 * i) for i in range(4))
    winches = (WinchState(0.30 + 0.01 * math.sin(t), 0.0, 0.05), WinchState(0.30, 0.0, 0.05))
    half = 0.5 * yaw * t
    imu = ImuSample(
        t,
        k & 0xFFFF,
        t,
        (math.cos(half), 0.01, -0.02, math.sin(half)),
        (0.3 * math.sin(2.0 * t), 0.1 * math.cos(3.0 * t), 9.81),
        (0.3 * math.sin(2.0 * t), 0.1 * math.cos(3.0 * t), 0.0),
        (0.01, -0.02, yaw),
        0,
    )
    return MotorSample(t, wheels, winches), imu


def _ticker(estimator: Any) -> Callable[[int, dict[str, list[float]]], None]:
    cfg = daemon_config.loads(f"robot: {{id: bench}}\ncontrol: {{rate_hz: {RATE_HZ}}}\n")
    controller = Controller(cfg, estimator, initial_tendon_m=(0.30, 0.30))
    period_s = 1.0 / RATE_HZ
    command = b'{"lin": 0.2, "yaw": 0.5}'
    clock = time.perf_counter

    def tick(k: int, out: dict[str, list[float]]) -> None:
        motors, imu = _readings(k, period_s)
        now_s = 100.0 + k * period_s
        controller.on_velocity(command, now_s)
        started = clock()
        result = controller.step(
            now_s=now_s,
            dt_s=period_s,
            t_unix_s=1.7e9 + now_s,
            motors=motors,
            motor_fault=None,
            imu=imu,
            imu_age_s=0.004,
        )
        stepped = clock()
        dumps(result.state)
        dumps(result.sensors)
        encoded = clock()
        out["policy"].append(result.policy_s)
        out["control"].append(stepped - started - result.policy_s)
        out["encode"].append(encoded - stepped)
        out["tick"].append(encoded - started)
        # Side by side, outside the tick's own figures: what the tick did before (issue 14).
        t0 = clock()
        jsonsafe.dumps(result.state)
        jsonsafe.dumps(result.sensors)
        t1 = clock()
        inputs_from_record(result.sensors)
        t2 = clock()
        vector.fill(imu=imu, motors=motors, wheel_command_m_s=result.sensors["wheels"]["command_m_s"])
        t3 = clock()
        out["encode: json + walk"].append(t1 - t0)
        out["inputs: record round trip"].append(t2 - t1)
        out["inputs: InputVector"].append(t3 - t2)

    vector = InputVector()
    return tick


def _ratio(slow: list[float], fast: list[float]) -> float:
    return float(np.median(slow)) / float(np.median(fast))


STAGES = (
    "policy",
    "control",
    "encode",
    "tick",
    "encode: json + walk",
    "inputs: InputVector",
    "inputs: record round trip",
)


def run() -> list[dict[str, object]]:
    artefact = load(ARTEFACT)
    estimators: dict[str, Any] = {
        f"artefact ({artefact.runtime})": artefact,
        "artefact (interpreter)": load(ARTEFACT, runtime="interpreter"),
        "numpy twin (the floor)": _Twin(artefact),
    }
    ticks = {name: _ticker(estimator) for name, estimator in estimators.items()}
    samples: dict[str, dict[str, list[float]]] = {name: {stage: [] for stage in STAGES} for name in ticks}
    counters = dict.fromkeys(ticks, 0)
    for name, tick in ticks.items():
        for _ in range(WARMUP):
            tick(counters[name], {stage: [] for stage in STAGES})
            counters[name] += 1
    order = list(ticks)
    shuffle = random.Random(SEED)
    for _ in range(ROUNDS):
        shuffle.shuffle(order)
        for name in order:
            for _ in range(BLOCK):
                ticks[name](counters[name], samples[name])
                counters[name] += 1
    floor_us = 1e6 * float(np.median(samples["numpy twin (the floor)"]["policy"]))
    rows: list[dict[str, object]] = []
    for name, stages in samples.items():
        row: dict[str, object] = {"estimator in the tick": name}
        for stage in STAGES:
            values = 1e6 * np.asarray(stages[stage])
            row[f"{stage} µs p50"] = round(float(np.median(values)), 1)
        row["tick µs p99"] = round(float(np.percentile(1e6 * np.asarray(stages["tick"]), 99)), 1)
        row["policy / numpy"] = f"{1e6 * float(np.median(stages['policy'])) / floor_us:.2f}×"
        row["json + walk / orjson"] = f"{_ratio(stages['encode: json + walk'], stages['encode']):.1f}×"
        row["record round trip / InputVector"] = (
            f"{_ratio(stages['inputs: record round trip'], stages['inputs: InputVector']):.1f}×"
        )
        rows.append(row)
    return rows


if __name__ == "__main__":
    from benchmarks.__main__ import table

    print(table(run()))
