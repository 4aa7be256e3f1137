"""``goatd data`` (what ``make data`` runs): simulated robot logs and Motive exports for training and testing.

Plays every run of a mix (bench/mixes/) faster than real time, one process per core, into ``--out``: per run a
robot log, a Motive CSV and a ground-truth sidecar (see bench/sim/dataset.py), plus ``manifest.json``. Prints
one line per finished run and a summary with the real-time factor.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from goatd.commands.arguments import CONFIG_SEARCH, find_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mix", default="default", help="mix name (bench/mixes/) or YAML path (default: default)")
    parser.add_argument("--out", default="data/sim", help="output directory (default: data/sim)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel runs (default: all cores)")
    parser.add_argument(
        "--estimator",
        help="the estimator artefact every DAgger rollout of the mix (an entry with estimator:) is driven by",
    )
    parser.add_argument(
        "--config",
        help=f"whose motors: section the simulated robot is assembled by (default: {CONFIG_SEARCH}, else built-in)",
    )


def run(args: argparse.Namespace) -> int:
    from bench.sim.mix import generate, load_mix, with_estimator
    from goatd.daemon import config

    if args.jobs < 1:
        print("goatd data: --jobs must be at least 1", file=sys.stderr)
        return 2
    path = find_config(args.config, required=False)
    cfg = config.load(path) if path else config.loads("robot: {id: sim}\n", source="<defaults>")
    mix = load_mix(args.mix)
    if args.estimator is not None:
        mix = with_estimator(mix, str(Path(args.estimator).resolve()))

    manifest = generate(mix, Path(args.out), motors=cfg.motors, jobs=args.jobs, progress=sys.stdout)
    logs = manifest["robot_log_s"]
    print(
        f"goatd data: {len(manifest['runs'])} runs, robot logs train {logs['train'] / 60:.1f} min, "
        f"test {logs['test'] / 60:.1f} min; {manifest['simulated_s'] / 60:.1f} min simulated in "
        f"{manifest['wall_s']:.0f} s on {manifest['jobs']} processes "
        f"({manifest['real_time_factor_per_core']:.1f}x real time per core); sha256 {manifest['sha256'][:12]}",
        flush=True,
    )
    return 0
