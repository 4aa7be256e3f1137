"""The clock offsets a sync tap would have measured, for ``goatd train --offsets`` and ``goatd eval --offsets``.

``python -m bench.sim.sync_offsets data/sim --out offsets.json`` reads each run's exact offset (mocap clock − robot
clock) from the generator's ``<run>.truth.json``, which the training pipeline itself never opens. A lab gets the
same file from a tap on the robot at the start of each take. ``--placed-only`` keeps the runs that the
cross-correlation already places with confidence, so that a training run set stays the same and only the
placement changes (README, "Exact clock offsets").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from policy.data.build import DatasetError, build_split, read_manifest


def sync_offsets(dataset_dir: Path, *, placed_only: bool = False) -> dict[str, float]:
    """Run name → exact offset in seconds for every run of the dataset's manifest that has a truth file."""
    manifest = read_manifest(dataset_dir)
    offsets: dict[str, float] = {}
    for entry in manifest["runs"]:
        # bench/sim/dataset.py writes <run>.truth.json beside the run's robot log.
        truth = (dataset_dir / str(entry["robot_log"])).parent / f"{entry['name']}.truth.json"
        try:
            offsets[str(entry["name"])] = float(
                json.loads(truth.read_text(encoding="utf-8"))["mocap_clock_minus_robot_clock_s"]
            )
        except FileNotFoundError:
            continue  # not a simulated run: nothing knows its offset
        except (KeyError, ValueError, TypeError) as exc:
            raise DatasetError(f"{truth}: no clock offset in it ({exc})") from None
    if placed_only:
        placed = {
            run.name
            for split in sorted({str(entry["split"]) for entry in manifest["runs"]})
            for run in build_split(dataset_dir, split)
            if run.alignment.get("confident")
        }
        offsets = {name: value for name, value in offsets.items() if name in placed}
    return offsets


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.sim.sync_offsets", description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="a goatd data output directory")
    parser.add_argument("--out", type=Path, help="JSON file to write (default: standard output)")
    parser.add_argument(
        "--placed-only", action="store_true", help="only the runs the cross-correlation places with confidence"
    )
    args = parser.parse_args(argv)
    try:
        offsets = sync_offsets(args.data, placed_only=args.placed_only)
    except DatasetError as exc:
        print(f"sync_offsets: {exc}", file=sys.stderr)
        return 1
    text = json.dumps(offsets, indent=1, sort_keys=True) + "\n"
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text, encoding="utf-8")
        print(f"sync_offsets: {len(offsets)} run(s) into {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
