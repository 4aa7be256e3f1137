"""``goatd train`` (what ``make train`` runs): train the belief encoder on a dataset and export the artefact.

Reads the dataset's training split (``goatd data`` output, or real recordings laid out the same way), trains
with the paper's recipe (policy/train.py) within ``--budget-s``, and writes the TorchScript artefact with its
metadata: the contract tables, the architecture, the dataset's SHA-256, the git revision, the training settings
and validation figures. ``--ungated`` trains the ablation without the belief encoder's gate.
"""

from __future__ import annotations

import argparse
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        action="append",
        help=(
            "dataset directory with manifest.json (default data/sim); repeat it to train on the training splits of "
            "several (a dataset and its DAgger rollouts)"
        ),
    )
    parser.add_argument("--out", help="artefact path (default policy/goat_estimator.pt, or _ungated.pt)")
    parser.add_argument("--ungated", action="store_true", help="the ablation: the same network without the gate")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--align-acceleration",
        action="store_true",
        help="align runs the motion and shape channels cannot with the IMU's acceleration too (policy/data/align.py)",
    )
    parser.add_argument(
        "--offsets",
        help="JSON file of manual clock offsets, run name -> mocap clock minus robot clock in s (a sync tap's): "
        "those runs are not aligned but placed so",
    )
    parser.add_argument("--epochs", type=int, default=80, help="at most this many epochs (early stopping)")
    parser.add_argument("--budget-s", type=float, default=12 * 60.0, help="wall-clock budget for training")
    parser.add_argument(
        "--velocity-weight",
        type=float,
        help="weight of the six velocity outputs in the loss, the others 1 (default: policy.train's; eq. 1: 1)",
    )
    parser.add_argument(
        "--patience", type=int, default=10, help="stop after this many epochs without a better validation loss"
    )


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from goatd.base.revision import git_revision
    from policy import export
    from policy.data.build import BuildOptions, build_split, read_manifest, read_offsets, unknown_offsets
    from policy.train import TrainSettings, summary, train, trainable

    velocity_weight = TrainSettings.velocity_weight if args.velocity_weight is None else args.velocity_weight
    if args.epochs < 1 or not args.budget_s > 0 or not velocity_weight > 0:
        print("goatd train: --epochs, --budget-s and --velocity-weight must be positive", file=sys.stderr)
        return 2
    out = Path(args.out or ("policy/goat_estimator_ungated.pt" if args.ungated else "policy/goat_estimator.pt"))
    started = time.monotonic()
    datasets = args.data or ["data/sim"]
    manifests = [read_manifest(path) for path in datasets]
    options = BuildOptions(acceleration_fallback=args.align_acceleration)
    offsets = read_offsets(args.offsets) if args.offsets else {}
    unknown = unknown_offsets(offsets, manifests)
    if unknown:
        print(f"goatd train: {args.offsets}: no run named {', '.join(unknown)}", file=sys.stderr)
        return 2
    built = [run for path in datasets for run in build_split(path, "train", manual_offsets_s=offsets, options=options)]
    runs, left_out = trainable(built)
    print(
        f"goatd train: {len(runs)} training runs from {len(datasets)} dataset(s) read in "
        f"{time.monotonic() - started:.0f} s",
        file=sys.stderr,
    )
    for run in left_out:
        print(f"goatd train: left out {run.name}: {run.meta['left_out']}", file=sys.stderr)
    if not runs:
        print("goatd train: no training run is aligned; give manual offsets or record more motion", file=sys.stderr)
        return 1
    settings = TrainSettings(
        seed=args.seed,
        gated=not args.ungated,
        epochs=args.epochs,
        budget_s=args.budget_s,
        patience=args.patience,
        velocity_weight=velocity_weight,
    )
    result = train(runs, settings, progress=sys.stderr)
    metadata = {
        "name": "goat belief encoder" + (" (ungated ablation)" if args.ungated else ""),
        "rate_hz": 20.0,
        # The first dataset is the one the evaluation's held-out split comes from; the others are rollouts.
        "dataset": _dataset(datasets[0], manifests[0]),
        "rollouts": [_dataset(path, manifest) for path, manifest in zip(datasets[1:], manifests[1:], strict=True)],
        "git_revision": git_revision(),
        "created_unix_s": time.time(),
        "training": {
            **summary(result),
            "left_out": {run.name: run.meta["left_out"] for run in left_out},
            "manual_offsets_s": offsets,
        },
        "metrics": {"validation_frame_point_rmse_mm": result.validation_frame_point_rmse_mm},
    }
    written = export.export(result.model, out, metadata)
    print(
        json.dumps(
            {
                "artefact": str(out),
                "epochs": result.epochs_run,
                "best_epoch": result.best_epoch,
                "validation_frame_point_rmse_mm": round(result.validation_frame_point_rmse_mm, 1),
                "wall_s": round(time.monotonic() - started, 1),
                "format": written["format"],
            }
        ),
        flush=True,
    )
    return 0


def _dataset(path: str, manifest: dict[str, object]) -> dict[str, object]:
    return {"path": str(path), "sha256": manifest.get("sha256"), "mix": manifest.get("mix")}
