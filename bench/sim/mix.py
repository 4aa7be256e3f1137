"""A dataset as data: which scenarios, with which seeds, in the training and the held-out test split.

A mix is a YAML file in ``bench/mixes/``::

    name: default
    train:
      - {scenario: a_static_circle, seeds: [1, 2, 3]}
    test:
      - {scenario: a_static_circle, seeds: [101], duration_s: 30}   # duration_s: optional override
      - {scenario: a_static_circle, seeds: [201], randomise: {}}    # randomised (bench/sim/randomisation.py)
      - {scenario: teleop_mixed, seeds: [9], estimator: policy/goat_estimator.pt}   # a DAgger rollout

The held-out split must not reuse a (scenario, seed) pair of the training split. :func:`generate` plays every
run in parallel processes (MuJoCo releases nothing to share: one core per run) and writes ``manifest.json``
beside the runs: every run with its files, scenario, kind and real-time factor, the dataset's SHA-256 and the
git revision of the generator.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, TextIO

from tqdm import tqdm  # type: ignore[import-untyped]

from bench.sim import scenario as scenarios
from bench.sim.dataset import RunResult, RunSpec, dataset_digest, generate_run
from bench.sim.randomisation import Randomise
from drivers.dynamixel.settings import MotorsSettings
from goatd.base.errors import ConfigError
from goatd.base.revision import git_revision
from goatd.base.schema import parse_yaml, section, setting

MIX_DIR = Path(__file__).resolve().parent.parent / "mixes"
REPO_ROOT = MIX_DIR.parent.parent
MANIFEST_SCHEMA = "goatd.dataset/1"


@dataclass(frozen=True, slots=True)
class MixEntry:
    scenario: str = setting(doc="scenario name (bench/scenarios/) or path")
    seeds: tuple[int, ...] = setting(doc="one run per seed")
    duration_s: float | None = setting(None, unit="s", doc="override of the scenario's duration", gt=0.0)
    randomise: Randomise | None = setting(
        None, doc="randomise these runs (the scenario becomes <name>_randomised, without its Table I label)"
    )
    estimator: str | None = setting(
        None,
        doc=(
            "DAgger rollouts: the daemon's PID, width and mixing on this estimator artefact's outputs drive these "
            "runs (the scenario becomes <name>_rollout, without its Table I label); a path from the repository root"
        ),
    )


@dataclass(frozen=True, slots=True)
class Mix:
    name: str = setting(doc="name of the dataset", pattern=scenarios.NAME_PATTERN)
    train: tuple[MixEntry, ...] = setting(doc="runs of the training split")
    test: tuple[MixEntry, ...] = setting((), doc="runs of the held-out split")

    def problems(self) -> list[tuple[str, str]]:
        train = {(e.scenario, s) for e in self.train for s in e.seeds}
        reused = sorted(
            f"{name} seed {seed}" for e in self.test for seed in e.seeds if (name := e.scenario, seed) in train
        )
        return [("test", f"expected held-out runs unseen in training, found {', '.join(reused)}")] if reused else []


def load_mix(name_or_path: str | Path) -> Mix:
    path = Path(name_or_path)
    if not path.suffix:
        path = MIX_DIR / f"{name_or_path}.yaml"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(path), [f"{path}: cannot read mix: {exc.strerror or exc}"]) from exc
    return section(Mix, parse_yaml(text, source=str(path)), source=str(path))


def with_estimator(mix: Mix, estimator: str) -> Mix:
    """``mix`` with every rollout entry (one with ``estimator:``) driven by ``estimator`` instead."""

    def entries(split: tuple[MixEntry, ...]) -> tuple[MixEntry, ...]:
        return tuple(e if e.estimator is None else dataclasses.replace(e, estimator=estimator) for e in split)

    if not any(e.estimator for e in (*mix.train, *mix.test)):
        raise ConfigError(mix.name, [f"{mix.name}: --estimator given, but no entry of the mix has estimator:"])
    return dataclasses.replace(mix, train=entries(mix.train), test=entries(mix.test))


def run_specs(mix: Mix) -> list[RunSpec]:
    """Every run of the mix, scenario files loaded and checked before anything is simulated."""
    specs = []
    problems = []
    for split, entries in (("train", mix.train), ("test", mix.test)):
        for entry in entries:
            try:
                loaded = scenarios.load(entry.scenario)
            except ConfigError as exc:
                problems += exc.problems
                continue
            if entry.duration_s is not None:
                loaded = dataclasses.replace(loaded, duration_s=entry.duration_s)
            if entry.randomise is not None:
                loaded = loaded.randomised(entry.randomise)
            estimator = None
            if entry.estimator is not None:
                path = Path(entry.estimator)
                estimator = str(path if path.is_absolute() else REPO_ROOT / path)
                if not Path(estimator).is_file():
                    problems.append(f"{mix.name}: {entry.scenario}: estimator: no artefact at {estimator}")
                    continue
                loaded = dataclasses.replace(loaded, name=f"{loaded.name}_rollout", label="")
            specs += [RunSpec(loaded, seed, split, estimator) for seed in entry.seeds]
    if problems:
        raise ConfigError(mix.name, problems)
    return specs


def run_line(result: RunResult, done: int, total: int) -> str:
    """``[  3/40] train a_static_circle_s1 ... 60 s simulated in 4.1 s (14.6x real time)``: one finished run."""
    return (
        f"[{done:3d}/{total}] {result.split:5s} {result.name:40s} {result.simulated_s:6.0f} s simulated"
        f" in {result.wall_s:5.1f} s ({result.real_time_factor:4.1f}x real time)"
    )


def generate(
    mix: Mix,
    out_dir: Path,
    *,
    motors: MotorsSettings,
    jobs: int | None = None,
    progress: TextIO | None = None,
) -> dict[str, Any]:
    """Play every run of ``mix`` into ``out_dir`` and write its manifest; returns the manifest.

    With ``progress`` (say sys.stdout), one line per finished run is written there (:func:`run_line`), and, only
    when it is a terminal, a bar of the runs done with the time left below those lines.
    """
    specs = run_specs(mix)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    workers = max(1, min(jobs or os.cpu_count() or 1, len(specs)))
    results: list[RunResult] = []
    shown = progress is not None and progress.isatty()  # a log or a pipe gets the lines alone, no animation
    # spawn, not fork: a forked MuJoCo or zenoh process inherits threads it cannot use.
    with (
        ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool,
        tqdm(total=len(specs), unit="run", file=progress, leave=False, disable=not shown) as bar,
    ):
        futures = [pool.submit(generate_run, spec, out_dir, motors=motors, run_index=i) for i, spec in enumerate(specs)]
        for future in as_completed(futures):
            result = future.result()
            results.append(result)
            if progress is not None:
                bar.write(run_line(result, len(results), len(specs)), file=progress)
                progress.flush()
                bar.update(1)
    results.sort(key=lambda r: (r.split, r.name))
    simulated = sum(r.simulated_s for r in results)
    busy = sum(r.wall_s for r in results)
    manifest = {
        "schema": MANIFEST_SCHEMA,
        "mix": mix.name,
        "git_revision": git_revision(),
        "sha256": dataset_digest(out_dir, results),
        "generated_unix_s": time.time(),
        "wall_s": time.perf_counter() - started,
        "jobs": workers,
        "simulated_s": simulated,
        "real_time_factor_per_core": simulated / busy if busy else 0.0,
        "robot_log_s": {split: sum(r.robot_log_s for r in results if r.split == split) for split in ("train", "test")},
        "runs": [dataclasses.asdict(r) | {"real_time_factor": r.real_time_factor} for r in results],
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return manifest
