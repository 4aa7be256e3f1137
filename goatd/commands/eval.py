"""``goatd eval``: the estimator (alone, and with the daemon's gyro correction after it as ``goatd run`` uses it),
the classical baseline and the ungated ablation on a dataset's test split.

Prints the report (policy/evaluation/: targets, comparison, the unforeseen faults, one Table I per estimator) and
writes ``eval.md``, ``eval.json`` and the figures (policy/plots.py) into ``--out``. The baseline
(policy/baseline.py) is calibrated on the same dataset's train split each time, in a few seconds.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from goatd.base.errors import GoatdError

DEFAULT_MODEL = "policy/goat_estimator.pt"


class EvalInputError(GoatdError):
    """A file or directory ``goatd eval`` was pointed at is missing."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default=DEFAULT_MODEL, help=f"estimator artefact (default: {DEFAULT_MODEL})")
    parser.add_argument("--ablation", help="the ungated ablation's artefact, scored alongside (optional)")
    parser.add_argument("--data", default="data/sim", help="dataset directory from `goatd data` (default: data/sim)")
    parser.add_argument("--out", default="reports/eval", help="output directory (default: reports/eval)")
    parser.add_argument("--split", default="test", help="split to score (default: test)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument(
        "--align-acceleration",
        action="store_true",
        help="align runs the motion and shape channels cannot with the IMU's acceleration too (policy/data/align.py)",
    )
    parser.add_argument(
        "--offsets",
        help="JSON file of manual clock offsets, run name -> mocap clock minus robot clock in s, as goatd train's",
    )
    parser.add_argument(
        "--embed-metrics",
        action="store_true",
        help="write the headline and unforeseen-fault figures into the artefacts' metadata (make train does, "
        "after training)",
    )
    parser.add_argument(
        "--baseline-gravity",
        choices=("accelerometer", "mti"),
        default="accelerometer",
        help="what corrects the baseline's gyro-integrated gravity: the accelerometer (default) or the MTi's "
        "own orientation output",
    )


def run(args: argparse.Namespace) -> int:
    data = Path(args.data)
    if not (data / "manifest.json").is_file():
        raise EvalInputError(f"{data}: no dataset there (no manifest.json; make one with `make data`)")
    for option, value in (("--model", args.model), ("--ablation", args.ablation)):
        if value is not None and not Path(value).is_file():
            raise EvalInputError(f"{option} {value}: no such file (train one with `make train`)")

    from goatd.base import jsonsafe
    from policy import baseline, export
    from policy.data.build import BuildOptions, build_split, read_manifest, read_offsets, unknown_offsets
    from policy.evaluation.report import write_reports
    from policy.evaluation.scoring import EstimatorReport, GyroCorrectedStepper, evaluate
    from policy.evaluation.unforeseen import embedded_metrics, unforeseen_faults

    options = BuildOptions(acceleration_fallback=args.align_acceleration)
    manifest = read_manifest(data)
    offsets = read_offsets(args.offsets) if args.offsets else {}
    unknown = unknown_offsets(offsets, [manifest])
    if unknown:
        raise EvalInputError(f"{args.offsets}: no run of {data} named {', '.join(unknown)}")
    test_runs = build_split(data, args.split, manual_offsets_s=offsets, options=options)
    if not test_runs:
        raise EvalInputError(f"{data}: the {args.split!r} split has no runs")
    train_runs = build_split(data, "train", manual_offsets_s=offsets, options=options)

    reports: dict[str, EstimatorReport] = {}
    estimator = export.load(args.model)
    reports["estimator"] = evaluate(estimator, test_runs, name="belief encoder", source=str(args.model))
    # What goatd run's PID sees: the same network with the gyro correction after it (goatd.daemon.estimate).
    reports["daemon"] = evaluate(
        GyroCorrectedStepper(estimator),
        test_runs,
        name="belief encoder + gyro correction",
        source="goatd run's estimate, control.gyro_correction_s at its default",
    )
    calibration = baseline.calibrate(train_runs)
    reports["baseline"] = evaluate(
        baseline.ClassicalBaseline(calibration, gravity_source=args.baseline_gravity),
        test_runs,
        name="rigid body + tendon map",
        source=f"fitted on {data}/train",
    )
    if args.ablation is not None:
        ablation = export.load(args.ablation)
        reports["ablation"] = evaluate(ablation, test_runs, name="ungated", source=str(args.ablation))

    out = Path(args.out)
    plots: list[Path] = []
    if not args.no_plots:
        from policy import plots as figures

        plots = figures.plot_all(reports, out)
    sha = str(manifest.get("sha256", ""))[:12]
    cal = calibration.to_dict()
    notes = [
        f"baseline calibration: sensor→frame rotation {cal['rotation_deg']:.2f}°, forward gain "
        f"{cal['forward_gain']:.3f}, gyro EMA α {cal['rate_alpha']:g}, rim-speed EMA α {cal['speed_alpha']:g}, "
        f"tendon map degree {cal['shape_degree']} on {cal['rows']} training rows; gravity corrected by the "
        f"{args.baseline_gravity}",
    ]
    # A moving run whose clock offset fell back to the prior has targets shifted in time by the clocks' error:
    # its velocity and morph scores then measure the alignment as much as the estimator.
    shaky = [r.name for r in test_runs if r.meta.get("kind") != "static" and not r.alignment.get("confident", True)]
    if shaky:
        notes.append(
            f"alignment not confident (clock prior used) for {len(shaky)} moving test run(s): {', '.join(shaky)}; "
            "their dynamic targets may be shifted in time"
        )
    md_path, json_path, text = write_reports(
        reports,
        out,
        dataset=f"{data} ({args.split} split{', sha256 ' + sha if sha else ''})",
        plots=[str(p) for p in plots],
        notes=notes,
    )
    print(text)
    print(f"goatd eval: wrote {md_path}, {json_path} and {len(plots)} figure(s) into {out}")
    if args.embed_metrics:
        faults = unforeseen_faults(reports["estimator"], reports.get("ablation"))
        for role, path in (("estimator", args.model), ("ablation", args.ablation)):
            if path is None:
                continue
            report = reports[role]
            e_row, a_row = report.scenario("(E)"), report.scenario("(A)")
            metrics = {
                "split": args.split,
                "dataset_sha256": str(manifest.get("sha256", "")),
                "headline": report.headline(),
                "scenario_e_frame_points_mm": e_row.metrics()["frame_points_mm"] if e_row else None,
                "scenario_a_frame_points_mm": a_row.metrics()["frame_points_mm"] if a_row else None,
                "unforeseen_faults": embedded_metrics(faults, role),
            }
            previous = export.load(path, threads=None).metadata.get("metrics")
            merged = (dict(previous) if isinstance(previous, dict) else {}) | {"evaluation": metrics}
            export.update_metadata(path, {"metrics": jsonsafe.plain(merged)})
            print(f"goatd eval: metrics written into {path}")
    return 0
