"""The paper profile's wind-down α, calibrated on the paper's yaw result: ``python -m bench.wind_down``
(``make wind-down``).

The paper gives its gains (yaw 1 / 0.01 / 0.01) but of eq. 3's α only that it is below 1, "to prevent saturation".
α decides what K_i can do: a steady error e leaves K_i e / (1 − α) in the integral, 0.2 e at α 0.95 and 4 e at
0.9975. So the paper's 0.11 rad/s of steady yaw error with its gains is a statement about α as much as about the
gains. This sweep runs bench/closed_loop.py's yaw experiment (the circle turning in place at 0.8 rad/s for 20 s,
the last 12 s scored), with the paper's gains and each of ``--alphas``, on every one of ``--seeds``, and reports
each α's steady error, mean (min–max) over the seeds. The grid value nearest the paper's figure is what
goatd/control/gains.py's ``PAPER_GAINS.wind_down`` ships; the report marks both. A value chosen to reproduce a
figure cannot also be evidence for it: the broken-wheel runs and the live evaluation are where the choice is
tested.

A long memory has a price this experiment does not show: after a turn, a sum built to make up the turn's slip keeps
the robot turning. So the sweep also runs bench/closed_loop.py's turn-tail experiment (the rover at 0.3 m/s turning
at 0.5 rad/s for 10 s, then told to go straight for 15 s) for ``TAIL_CASES``: the old α, the shipped α without and
with ``control.integral_reset_on_sign_change``, and reports how far the rover turned on after the turn ended.

Writes ``wind_down.md`` and ``wind_down.json`` to ``--out`` (default ``reports/closed_loop``). Exit status: 0 when
the sweep ran; 1 when the simulator or the daemon did not come up or died (the tail of its stderr printed); 2 for
bad arguments.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.closed_loop import (
    FULL,
    TAIL_AFTER_S,
    TAIL_LIN_M_S,
    TAIL_TURN_S,
    TAIL_YAW_RAD_S,
    YAW_COMMAND_RAD_S,
    Durations,
    Variant,
    closed,
    turn_tail_run,
    yaw_run,
)
from bench.report_files import write_report
from bench.sim.rig import RigError
from goatd.base.revision import git_revision
from goatd.control.gains import PAPER_GAINS

PAPER_ERROR_RAD_S = 0.11
"""The paper's steady yaw error with its PID and gains (§IV-C)."""
ALPHAS = (0.95, 0.99, 0.995, 0.9975, 0.999, 1.0)
REFERENCE_RATE_HZ = 20.0
"""The rate α is per step at (control.pid_reference_rate_hz's default, the paper's)."""


def memory_s(alpha: float) -> float:
    """The integral's memory at ``alpha``: the time constant −1 / (ln α · 20 Hz), s (inf for a plain sum)."""
    return math.inf if alpha >= 1.0 else (-1.0 / (math.log(alpha) * REFERENCE_RATE_HZ) if alpha > 0.0 else 0.0)


TAIL_CASES = (
    Variant("alpha_0.95", "α 0.95, reset on a sign change", closed("paper", wind_down=0.95)),
    Variant(
        "shipped_no_reset",
        f"α {PAPER_GAINS.wind_down:g}, no reset",
        closed("paper", integral_reset_on_sign_change=False),
    ),
    Variant("shipped", f"α {PAPER_GAINS.wind_down:g}, reset on a sign change (shipped)", closed("paper")),
)
"""The turn-tail cases: the paper profile with the old α, and with its own α without and with the reset."""


def variant(alpha: float) -> Variant:
    """The yaw experiment's paper-profile variant with ``alpha`` in place of the profile's α."""
    return Variant(f"alpha_{alpha:g}", f"paper gains, α {alpha:g}", closed("paper", wind_down=alpha))


def sweep(
    tmp: Path, alphas: Sequence[float], seeds: Sequence[int], *, estimator: Path | None, durations: Durations
) -> list[dict[str, Any]]:
    """Every α's yaw run on every seed (seed by seed, so a slow drift of the host spreads over all of them)."""
    runs = []
    for seed in seeds:
        for alpha in alphas:
            print(f"wind-down: seed {seed}, α {alpha:g}", file=sys.stderr, flush=True)
            run = yaw_run(tmp, variant(alpha), seed, estimator=estimator, durations=durations)
            runs.append({"alpha": alpha, **{k: v for k, v in run.items() if k != "trace"}})
    return runs


def tails(tmp: Path, cases: Sequence[Variant], seeds: Sequence[int], *, estimator: Path | None) -> list[dict[str, Any]]:
    """Every case's turn-tail run on every seed."""
    runs = []
    for seed in seeds:
        for case in cases:
            print(f"wind-down: seed {seed}, turn tail, {case.name}", file=sys.stderr, flush=True)
            runs.append({"name": case.name, **turn_tail_run(tmp, case, seed, estimator=estimator)})
    return runs


def summarise_tails(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per case (in the order first run): the mean and min–max over the seeds of the heading turned after the turn
    command ended, in degrees, and of the turn itself."""
    rows = []
    for key in dict.fromkeys(r["variant"] for r in runs):
        mine = [r for r in runs if r["variant"] == key]
        after = np.degrees([r["after_rad"] for r in mine])
        rows.append(
            {
                "variant": key,
                "name": mine[0]["name"],
                "turn_deg": float(np.degrees(np.mean([r["turn_rad"] for r in mine]))),
                "after_deg": float(np.mean(after)),
                "after_min_deg": float(np.min(after)),
                "after_max_deg": float(np.max(after)),
                "after_last_5_s_deg": float(np.degrees(np.mean([r["after_last_5_s_rad"] for r in mine]))),
                "seeds": len(mine),
            }
        )
    return rows


def summarise(runs: Sequence[Mapping[str, Any]], shipped: float = PAPER_GAINS.wind_down) -> dict[str, Any]:
    """Per α (in the order first run): the mean and min–max over the seeds of the steady error and the true rate;
    the α whose mean error is nearest the paper's, and the shipped one."""
    rows = []
    for alpha in dict.fromkeys(r["alpha"] for r in runs):
        errors = [r["steady_error_rad_s"] for r in runs if r["alpha"] == alpha]
        rates = [r["true_yaw_rate_rad_s"] for r in runs if r["alpha"] == alpha]
        rows.append(
            {
                "alpha": alpha,
                "memory_s": memory_s(alpha),
                "steady_share": PAPER_GAINS.yaw.ki / (1.0 - alpha) if alpha < 1.0 else math.inf,
                "error_rad_s": float(np.mean(errors)),
                "error_min_rad_s": float(np.min(errors)),
                "error_max_rad_s": float(np.max(errors)),
                "true_yaw_rate_rad_s": float(np.mean(rates)),
                "seeds": len(errors),
            }
        )
    nearest = min(rows, key=lambda r: abs(r["error_rad_s"] - PAPER_ERROR_RAD_S))["alpha"] if rows else None
    return {"rows": rows, "nearest_alpha": nearest, "shipped_alpha": shipped, "paper_error_rad_s": PAPER_ERROR_RAD_S}


def markdown(report: Mapping[str, Any]) -> str:
    summary = report["summary"]
    lines = [
        "# The paper profile's wind-down α (`make wind-down`)",
        "",
        f"The circle turning in place at {report['yaw_command_rad_s']:g} rad/s with the paper's gains (yaw K_p "
        f"{PAPER_GAINS.yaw.kp:g}, K_i {PAPER_GAINS.yaw.ki:g}, K_d {PAPER_GAINS.yaw.kd:g}) and each α; the steady "
        f"error over the last {report['durations']['yaw_scored_s']:g} s of a {report['durations']['yaw_turn_s']:g} s "
        f"turn, mean (min–max) over seeds {', '.join(map(str, report['seeds']))}. The paper: "
        f"{summary['paper_error_rad_s']:g} rad/s. Revision {report['revision']}, {report['wall_s'] / 60:.1f} min.",
        "",
        "| α | memory at 20 Hz, s | K_i / (1 − α) | steady yaw error, rad/s | true yaw rate, rad/s | |",
        "|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        marks = [
            m
            for m, on in (
                ("nearest the paper's", row["alpha"] == summary["nearest_alpha"]),
                ("**shipped**", row["alpha"] == summary["shipped_alpha"]),
            )
            if on
        ]
        memory = "∞" if math.isinf(row["memory_s"]) else f"{row['memory_s']:.1f}"
        share = "∞" if math.isinf(row["steady_share"]) else f"{row['steady_share']:.2f}"
        lines.append(
            f"| {row['alpha']:g} | {memory} | {share} | {row['error_rad_s']:.3f} ({row['error_min_rad_s']:.3f}–"
            f"{row['error_max_rad_s']:.3f}) | {row['true_yaw_rate_rad_s']:.3f} | {', '.join(marks)} |"
        )
    lines += [
        "",
        "The α nearest the paper's figure is chosen to reproduce it, so this table is a calibration, not evidence;",
        "`make closed-loop` (the broken wheel, heading hold) and `make live-eval` test the choice on runs it was not",
        "chosen on.",
        "",
    ]
    tail_rows = summarise_tails(report.get("tails", []))
    if tail_rows:
        lines += [
            "## After a turn",
            "",
            f"The rover at {TAIL_LIN_M_S:g} m/s turning at {TAIL_YAW_RAD_S:g} rad/s for {TAIL_TURN_S:g} s, then told "
            f"to go straight for {TAIL_AFTER_S:g} s: how far it turned on once the turn command had ended, mean "
            "(min–max) over the seeds.",
            "",
            "| case | the turn ° | turned on after it ° | in its last 5 s ° |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['name']} | {r['turn_deg']:.0f} | {r['after_deg']:.1f} ({r['after_min_deg']:.1f}–"
            f"{r['after_max_deg']:.1f}) | {r['after_last_5_s_deg']:.1f} |"
            for r in tail_rows
        ]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.wind_down", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("reports/closed_loop"))
    parser.add_argument("--alphas", type=float, nargs="+", default=list(ALPHAS), help="the α to run, each in [0, 1]")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="the simulator's noise seeds")
    parser.add_argument("--estimator", type=Path, help="estimator artefact (default: the shipped one)")
    parser.add_argument("--no-tail", action="store_true", help="the yaw sweep alone, without the turn-tail runs")
    args = parser.parse_args(argv)
    if not all(0.0 <= a <= 1.0 for a in args.alphas):
        parser.error(f"every α must be in [0, 1], found {args.alphas}")
    started = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="wind_down_") as tmp:
            runs = sweep(Path(tmp), args.alphas, args.seeds, estimator=args.estimator, durations=FULL)
            tail_runs = [] if args.no_tail else tails(Path(tmp), TAIL_CASES, args.seeds, estimator=args.estimator)
    except RigError as exc:
        print(f"python -m bench.wind_down: {exc}", file=sys.stderr)
        return 1
    report: dict[str, Any] = {
        "seeds": args.seeds,
        "revision": git_revision(),
        "wall_s": time.monotonic() - started,
        "durations": {"yaw_turn_s": FULL.yaw_turn_s, "yaw_scored_s": FULL.yaw_scored_s},
        "yaw_command_rad_s": YAW_COMMAND_RAD_S,
        "runs": runs,
        "tails": tail_runs,
    }
    report["summary"] = summarise(runs)
    text = markdown(report)
    write_report(args.out, "wind_down", report, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
