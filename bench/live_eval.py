"""The estimator measured live, in the loop it runs in: ``python -m bench.live_eval`` (``make live-eval``).

Each seed is one continuous run on the rig (bench/sim/rig.py): a fresh ``goatd sim`` with that noise seed, a
``goatd run`` with the estimator (default: the shipped one) and the default config (the paper's gains, PID on,
the estimated W; only the motor replies are waited for longer, ``LINK_YAML``), and this process as the operator
sending ``cmd/vel`` through a script of named segments: standing still, rover straight at 0.3 m/s, a knock on
the payload while driving, a broken wheel the training never used (rear-left at 60 %), a morph rover -> circle
while still, and the circle yawing in place at ±0.5 and ±1.0 rad/s. Truth is the simulator's motion capture,
reduced to the compliance-centric frame by the training pipeline's own functions (bench/sim/truth.py).

Each segment is scored on its steady part, from its settling margin to its end, at the instants of the daemon's
``state`` messages (the truth interpolated there, no latency compensated):

* u_x and yaw-rate mean absolute error of the estimate;
* the estimate's least-squares gain on the truth, Σ est·truth / Σ truth², through the origin (the segment's mean
  is kept): the question is whether the estimate reads the size of the motion, the level a PID acts on; with
  the mean removed only the wobble about a steady turn would be left, mostly noise. Where the truth's RMS is
  below the error target the gain compares noise with noise and is reported as n/a;
* the side speed u_y, true and estimated means, reported without a target (heading hold's line term reads it).

Targets in every segment: u_x ≤ 20 mm/s, yaw ≤ 0.03 rad/s, gains 0.95-1.05. A cell is the mean over the seeds
and its spread is their min-max; a target is met or missed on the mean. A segment with too few estimates, or
too little motion capture at their instants (``MIN_COVERAGE``), is flagged (no estimate / no truth), never
scored; ``--mute-mocap SEGMENT`` drops the motion capture of a segment, as an occluded capture volume would, to
check that it is. Writes ``live.md``, ``live.json`` and ``live.png`` (the first seed's estimate against the
truth, the scored parts shaded) to ``--out`` (default ``reports/live``).

Exit status: 0 when the evaluation ran, targets met or not; 1 when the simulator or the daemon did not come up
or died (the tail of its stderr is printed), and with ``--strict`` when a target is missed or a segment could
not be scored; 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from bench.report_files import write_report
from bench.sim.drive import Event, Recording, Script, Segment, drive
from bench.sim.rig import RigError
from bench.sim.truth import Estimates, Truth, WindowScore, compare, state_rate_hz
from goatd.base import jsonsafe
from goatd.base.revision import git_revision
from goatd.daemon import DaemonSettings

ROBOT = "live"


def link_yaml(baudrate: int = 1_000_000) -> str:
    """The daemon's motors section here (:data:`LINK_YAML`), with the bus at ``baudrate`` bit/s."""
    return f"motors: {{reply_margin_s: 0.015, read_budget_s: 0.045, baudrate: {baudrate}}}\n"


LINK_YAML = link_yaml()
"""Wider motor-reply timeouts than the robot's (4 ms of slack on each reply, 30 ms a tick): this measures the
estimator, and a host busy with other work starves the emulated motors' threads, which at the robot's timeouts
loses the readings, and with them the estimate, of up to a third of the ticks (flagged motors.read, motors.busy
or motors.timeout in the state). 15 ms of slack still leaves room in the budget, just inside the 50 ms tick, for
a retry; a slack as long as the tick makes one lost reply overrun it."""

FORWARD_M_S = 0.3
KNOCK = {"knock": {"force_n": [0.0, 50.0, 0.0], "duration_s": 0.1}}
"""Sideways (world +y, to the left of the start heading) on the payload, for 0.1 s."""


def _straight(duration_s: float, settle_s: float) -> Segment:
    return Segment("rover_straight", f"rover straight at {FORWARD_M_S} m/s", duration_s, FORWARD_M_S, settle_s=settle_s)


def _knock(duration_s: float, at_s: float) -> Segment:
    what = f"rover at {FORWARD_M_S} m/s, the payload knocked sideways {at_s:g} s in (the knock scored)"
    return Segment("rover_knock", what, duration_s, FORWARD_M_S, settle_s=at_s / 2, events=(Event(at_s, KNOCK),))


def _broken_wheel(duration_s: float, settle_s: float) -> Segment:
    """The rear-left wheel at 60 % of its goal (a wheel and a factor the training never used), restored at the
    segment's end."""

    def wheel(factor: float) -> dict[str, Any]:
        return {"wheel_scale": {"wheel": "rear_left", "factor": factor}}

    what = f"rover straight at {FORWARD_M_S} m/s, rear-left wheel at 60 %"
    events = (Event(0.0, wheel(0.6)), Event(duration_s, wheel(1.0)))
    return Segment("rover_broken_wheel", what, duration_s, FORWARD_M_S, settle_s=settle_s, events=events)


def _yaw(shape: str, rate_rad_s: float, duration_s: float = 10.0, settle_s: float = 3.0) -> Segment:
    what = f"{shape} yawing in place at {rate_rad_s:+.1f} rad/s"
    return Segment(f"{shape}_yaw_{rate_rad_s:+.1f}", what, duration_s, yaw_rad_s=rate_rad_s, settle_s=settle_s)


def _still(duration_s: float, settle_s: float) -> Segment:
    return Segment("rover_still", "rover standing still", duration_s, settle_s=settle_s)


FULL = Script(
    "full",
    "rover",
    (
        _still(4.0, 1.0),
        _straight(12.0, 3.0),
        _knock(8.0, 2.0),
        _broken_wheel(15.0, 3.0),
        Segment("stop", "stopping (not scored)", 3.0, scored=False),
        Segment("morph_rover_circle", "standing still, morphing rover -> circle (about 12 s)", 16.0, settle_s=1.0,
                events=(Event(0.0, morph="circle"),)),
        *(_yaw("circle", rate) for rate in (0.5, -0.5, 1.0, -1.0)),
    ),
)  # fmt: skip
SMOKE = Script(
    "smoke",
    "rover",
    (
        _still(2.0, 0.5),
        _straight(6.0, 2.0),
        _knock(4.0, 1.0),
        _broken_wheel(6.0, 2.0),
        _yaw("rover", -1.0, 5.0, 2.0),
    ),
)
"""Under 25 s of simulated time: the test suite's check that the evaluation runs end to end."""
SCRIPTS = {s.name: s for s in (FULL, SMOKE)}


@dataclass(frozen=True, slots=True)
class Targets:
    """Issue 10's live targets, the same in every segment."""

    u_x_mae_m_s: float = 0.020
    yaw_mae_rad_s: float = 0.03
    gain_low: float = 0.95
    gain_high: float = 1.05


TARGETS = Targets()
ERRORS = ("u_x_mae_m_s", "yaw_mae_rad_s")
GAINS = ("u_x_gain", "yaw_gain")
LABELS = {"u_x_mae_m_s": "u_x MAE", "yaw_mae_rad_s": "yaw MAE", "u_x_gain": "u_x gain", "yaw_gain": "yaw gain"}
MEANS = (
    "coverage",
    "u_x_true_m_s",
    "u_x_estimate_m_s",
    "yaw_true_rad_s",
    "yaw_estimate_rad_s",
    "u_y_true_m_s",
    "u_y_estimate_m_s",
)


def score_run(recording: Recording, script: Script, truth: Truth, estimates: Estimates) -> dict[str, WindowScore]:
    """Every scored segment of one run, on its steady part."""
    rate_hz, floor = state_rate_hz(estimates), (TARGETS.u_x_mae_m_s, TARGETS.yaw_mae_rad_s)
    return {
        segment.name: compare(truth, estimates, start + segment.settle_s, end, rate_hz=rate_hz, gain_floor=floor)
        for segment, (start, end) in zip(script.segments, recording.spans, strict=True)
        if segment.scored
    }


def fault_ticks(recording: Recording, script: Script) -> dict[str, dict[str, int]]:
    """Per scored segment, the faults the daemon flagged on its scored ticks (why an estimate is missing)."""
    spans = zip(script.segments, recording.spans, strict=True)
    return {seg.name: recording.faults(start + seg.settle_s, end) for seg, (start, end) in spans if seg.scored}


def _verdict(metric: str, mean: float) -> str:
    if not np.isfinite(mean):
        return "n/a"
    if metric in GAINS:
        return "pass" if TARGETS.gain_low <= mean <= TARGETS.gain_high else "FAIL"
    return "pass" if mean <= getattr(TARGETS, metric) else "FAIL"


def summarise(names: Sequence[str], seeds: Sequence[int], runs: Sequence[dict[str, WindowScore]]) -> dict[str, Any]:
    """Per segment and figure, the mean over the seeds that scored it, their min and max, and the verdict on the
    mean; a segment that some seed could not score is not judged."""
    rows: list[dict[str, Any]] = []
    misses: list[str] = []
    unscored: list[str] = []
    met: list[str] = []
    for name in names:
        scores = [run[name] for run in runs]
        flags = {str(seed): s.flag for seed, s in zip(seeds, scores, strict=True) if s.flag}
        cells: dict[str, dict[str, Any]] = {}
        for metric in ERRORS + GAINS + MEANS:
            values = np.array([getattr(s, metric) for s in scores])
            v = values[np.isfinite(values)]
            mean, low, high = (float(f(v)) if v.size else np.nan for f in (np.mean, np.min, np.max))
            cells[metric] = {"mean": mean, "min": low, "max": high, "seeds": int(v.size)}
            if metric in ERRORS + GAINS:
                cells[metric]["verdict"] = "not judged" if flags else _verdict(metric, mean)
        missed = [f"{name} {LABELS[m]}" for m in ERRORS + GAINS if cells[m]["verdict"] == "FAIL"]
        misses += missed
        if flags:
            unscored.append(name)
        elif not missed:
            met.append(name)
        rows.append({"segment": name, "flags": flags, "cells": cells})
    return {"rows": rows, "misses": misses, "unscored": unscored, "met": met, "all_met": not misses and not unscored}


def _lag(truth: Truth) -> dict[str, float]:
    """The simulator's lag behind real time over the run, s."""
    lag = truth.lag_s if truth.lag_s.size else np.full(1, np.nan)
    return {"median": float(np.median(lag)), "max": float(np.max(lag))}


def trace(recording: Recording, truth: Truth, est: Estimates) -> dict[str, list[float]]:
    """The run's estimate and truth (u_x m/s, yaw rate rad/s) at the state instants, the time from the first
    segment's start: the plot's data."""
    t0 = recording.spans[0][0]
    keep = est.t_s >= t0 - 1.0
    true_u, true_yaw = truth.at(est.t_s[keep])
    return {
        "t_s": np.round(est.t_s[keep] - t0, 3).tolist(),
        "u_x_estimate": np.round(est.lin_vel_m_s[keep, 0], 4).tolist(),
        "u_x_truth": np.round(true_u, 4).tolist(),
        "yaw_estimate": np.round(est.ang_vel_rad_s[keep, 2], 4).tolist(),
        "yaw_truth": np.round(true_yaw, 4).tolist(),
    }


# --- the report -----------------------------------------------------------------------------------------------


def _cell(cell: dict[str, Any], scale: float, digits: int, seeds: int) -> str:
    if cell["mean"] is None or not np.isfinite(cell["mean"]):  # NaN, or null read back from live.json
        return {"not judged": "not scored", None: "—"}.get(cell.get("verdict"), str(cell.get("verdict")))
    text = f"{cell['mean'] * scale:.{digits}f}"
    if seeds > 1:
        text += f" ({cell['min'] * scale:.{digits}f}–{cell['max'] * scale:.{digits}f})"
    if cell["seeds"] < seeds:
        text += f" [{cell['seeds']} of {seeds} seeds]"
    return text + (f" {cell['verdict']}" if "verdict" in cell else "")


def _faults(report: dict[str, Any], seed: int, segment: str) -> str:
    """The faults the daemon flagged most often in a segment of one seed's run, for a segment left unscored."""
    ticks = next(r["fault_ticks"][segment] for r in report["runs"] if r["seed"] == seed)
    return f" ({', '.join(f'{name} ×{n}' for name, n in list(ticks.items())[:3])})" if ticks else ""


def markdown(report: dict[str, Any]) -> str:
    summary, seeds, n = report["summary"], report["seeds"], len(report["seeds"])
    segments = {s["name"]: s for s in report["segments"]}
    lines = [
        "# The estimator live, in the loop it runs in (`make live-eval`)",
        "",
        f"`python -m bench.live_eval --script {report['script']} --seeds {' '.join(map(str, seeds))} "
        f"--rate {report.get('rate_hz', 20.0):g} --baud {report.get('baudrate', 1_000_000)}"
        f"{' --trained-rate' if report.get('trained_rate') else ''}`: estimator "
        f"`{report['estimator']}`, revision {report['revision']}, {report['wall_s'] / 60:.1f} min wall.",
        "",
        "The real `goatd run` (default config: the paper's gains, PID on, the estimated W; wider motor-reply "
        "timeouts, so that a busy host does not starve the estimator of readings) on `goatd sim`, one "
        "continuous scripted drive per seed (the simulator's noise seed). Truth: the simulated motion capture, "
        "reduced to the compliance-centric frame as the training targets are. Each segment is scored on its steady "
        "part (from its settling margin to its end) at the instants of the daemon's `state` messages. A cell is the "
        f"mean over {n} seed(s) (min–max). Gain: Σ est·truth / Σ truth² through the origin (the mean kept: does the "
        "estimate read the size of the motion?), n/a where the truth's RMS is below the error target. Targets: "
        f"u_x MAE ≤ {TARGETS.u_x_mae_m_s * 1e3:g} mm/s, yaw MAE ≤ {TARGETS.yaw_mae_rad_s:g} rad/s, gains "
        f"{TARGETS.gain_low:g}–{TARGETS.gain_high:g}; met or missed on the mean.",
        "",
        f"**{len(summary['met'])} of {len(summary['rows'])} segments meet every target.**"
        + (f" Missed: {', '.join(summary['misses'])}." if summary["misses"] else "")
        + (f" Not scored: {', '.join(summary['unscored'])}." if summary["unscored"] else ""),
    ]
    for r in report["repeated"]:
        why = ", ".join(f"{k} {v}" for k, v in r["unscored"].items())
        lines.append(f"\nSeed {r['seed']}, run {r['run']} set aside and run again (a busy host): {why}.")
    if report["muted_mocap"]:
        lines.append(f"\nMotion capture dropped on purpose (`--mute-mocap`): {', '.join(report['muted_mocap'])}.")
    lines += [
        "",
        "| segment | scored s | u_x MAE mm/s | yaw MAE rad/s | u_x gain | yaw gain |",
        "|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        seg, c = segments[row["segment"]], row["cells"]
        flags = "; ".join(
            f"seed {k}: **{v}**{_faults(report, int(k), row['segment'])}" for k, v in row["flags"].items()
        )
        name = row["segment"] + (f" ({flags})" if flags else "")
        errors = f"{_cell(c['u_x_mae_m_s'], 1e3, 1, n)} | {_cell(c['yaw_mae_rad_s'], 1, 3, n)}"
        gains = f"{_cell(c['u_x_gain'], 1, 2, n)} | {_cell(c['yaw_gain'], 1, 2, n)}"
        lines.append(f"| {name} | {seg['settle_s']:g}–{seg['duration_s']:g} | {errors} | {gains} |")
    lines += [
        "",
        "## What the robot did and what the daemon read (means over the scored part)",
        "",
        "| segment | drive | ticks compared % | u_x true m/s | u_x estimated m/s | yaw true rad/s | yaw estimated "
        "rad/s | u_y true m/s | u_y estimated m/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        c = row["cells"]
        lines.append(
            f"| {row['segment']} | {segments[row['segment']]['what']} | {_cell(c['coverage'], 100, 0, n)} | "
            f"{_cell(c['u_x_true_m_s'], 1, 3, n)} | "
            f"{_cell(c['u_x_estimate_m_s'], 1, 3, n)} | {_cell(c['yaw_true_rad_s'], 1, 3, n)} | "
            f"{_cell(c['yaw_estimate_rad_s'], 1, 3, n)} | {_cell(c['u_y_true_m_s'], 1, 3, n)} | "
            f"{_cell(c['u_y_estimate_m_s'], 1, 3, n)} |"
        )
    walls = ", ".join(f"seed {r['seed']} {r['wall_s']:.0f} s" for r in report["runs"])
    lags = ", ".join(
        f"{r['simulator_lag_s']['median']:.3f} / {r['simulator_lag_s']['max']:.3f}" for r in report["runs"]
    )
    lines += [
        "",
        f"Wall time per run (bring-up included): {walls}. The simulator's lag behind real time, median / largest, s "
        f"(the truth is placed on the host's clock with it): {lags}. Plot: `live.png` (seed {seeds[0]}).",
    ]
    return "\n".join(lines) + "\n"


def plot(report: dict[str, Any], path: Path) -> None:
    """The first seed's estimate against the truth, u_x and yaw rate, each segment's scored part shaded."""
    run = report["runs"][0]
    trace, spans = run["trace"], run["spans_s"]
    fig = Figure(figsize=(13, 6.5))  # the Agg canvas, without pyplot's global state
    axes = fig.subplots(2, 1, sharex=True)
    for ax, quantity, unit in zip(axes, ("u_x", "yaw"), ("m/s", "rad/s"), strict=True):
        ax.plot(trace["t_s"], trace[f"{quantity}_truth"], color="k", linewidth=1.0, label="truth (motion capture)")
        ax.plot(trace["t_s"], trace[f"{quantity}_estimate"], color="tab:red", linewidth=1.0, label="estimate (state)")
        for k, (segment, (start, end)) in enumerate(zip(report["segments"], spans, strict=True)):
            if segment["scored"]:
                ax.axvspan(start + segment["settle_s"], end, color=f"C{k % 10}", alpha=0.12, linewidth=0)
            ax.axvline(start, color="0.6", linewidth=0.5)
        ax.set_ylabel(f"{'forward velocity u_x' if quantity == 'u_x' else 'yaw rate'}, {unit}")
        ax.grid(alpha=0.3)
    for segment, (start, end) in zip(report["segments"], spans, strict=True):
        axes[0].text((start + end) / 2, 1.01, segment["name"], transform=axes[0].get_xaxis_transform(),
                     rotation=30, fontsize=7, ha="left", va="bottom")  # fmt: skip
    axes[0].legend(fontsize=8, loc="lower right")
    axes[1].set_xlabel(f"time from the first segment's start, s (seed {run['seed']}; shaded: scored)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# --- the command ----------------------------------------------------------------------------------------------


def _run_seed(
    tmp: Path, script: Script, seed: int, config: str, *, mute: Sequence[str], attempts: int, sim_yaml: str = ""
) -> tuple[Recording, tuple[Truth, Estimates], dict[str, WindowScore], list[dict[str, Any]]]:
    """One seed's run, scored, repeated (up to ``attempts`` runs in all) while a segment that was not muted is left
    without estimates or truth: a host too busy to keep the simulator and the daemon's link to it in real time
    says nothing of the estimator. The runs set aside are returned too, each with what it left unscored and why."""
    set_aside: list[dict[str, Any]] = []
    while True:
        print(f"live-eval: seed {seed}, {script.name} script, run {len(set_aside) + 1}", file=sys.stderr, flush=True)
        recording = drive(tmp, script, seed, ROBOT, config, sim_yaml=sim_yaml)
        muted = [span for g, span in zip(script.segments, recording.spans, strict=True) if g.name in mute]
        observation = recording.observed(muted)
        scores = score_run(recording, script, *observation)
        unscored = {name: score.flag for name, score in scores.items() if score.flag and name not in mute}
        if not unscored or len(set_aside) + 1 >= attempts:
            return recording, observation, scores, set_aside
        faults = fault_ticks(recording, script)
        set_aside.append({"seed": seed, "run": len(set_aside) + 1, "unscored": unscored, "fault_ticks": faults})


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.live_eval", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="the simulator's noise seeds")
    parser.add_argument("--script", choices=tuple(SCRIPTS), default="full", help="the drive (default full)")
    parser.add_argument("--estimator", type=Path, help="estimator artefact (default: the shipped one)")
    parser.add_argument(
        "--rate",
        type=float,
        default=20.0,
        metavar="HZ",
        help="the daemon's control.rate_hz (default 20: the estimator's training rate)",
    )
    parser.add_argument(
        "--baud", type=int, default=1_000_000, metavar="BIT_S", help="motors.baudrate, the daemon's and the simulator's"
    )
    parser.add_argument(
        "--trained-rate",
        action="store_true",
        help="step the estimator at its training rate in a faster loop (daemon.estimator_every_tick: false)",
    )
    parser.add_argument(
        "--read-grace", type=float, metavar="S", help="control.read_grace_s (default 0.012; 0: hold at once)"
    )
    parser.add_argument("--read-ahead", type=float, metavar="S", help="daemon.read_ahead_s (default the shipped 0)")
    parser.add_argument("--out", type=Path, default=Path("reports/live"))
    parser.add_argument("--strict", action="store_true", help="exit 1 when a target is missed or a segment unscored")
    parser.add_argument(
        "--attempts", type=int, default=3, help="runs of a seed at most, while one leaves a segment unscored"
    )
    parser.add_argument(
        "--mute-mocap", action="append", default=[], metavar="SEGMENT", help="drop this segment's motion capture"
    )
    args = parser.parse_args(argv)
    script = SCRIPTS[args.script]
    unknown = sorted(set(args.mute_mocap) - {s.name for s in script.scored})
    if unknown:
        parser.error(f"--mute-mocap: no scored segment {', '.join(unknown)} in the {script.name} script")
    if args.attempts < 1:
        parser.error("--attempts: at least 1")
    if not 1.0 <= args.rate <= 200.0:
        parser.error("--rate: 1..200 Hz, as control.rate_hz")
    grace = "" if args.read_grace is None else f", read_grace_s: {args.read_grace}"
    config = link_yaml(args.baud) + f"control: {{rate_hz: {args.rate}{grace}}}\n"
    daemon_section = [] if args.read_ahead is None else [f"read_ahead_s: {args.read_ahead}"]
    if args.estimator is not None:
        daemon_section.append(f"estimator: {jsonsafe.dumps(str(args.estimator.resolve()))}")
    if args.trained_rate:
        daemon_section.append("estimator_every_tick: false")
    if daemon_section:
        config += f"daemon: {{{', '.join(daemon_section)}}}\n"
    started = time.monotonic()
    runs, repeated = [], []
    try:
        with tempfile.TemporaryDirectory(prefix="live_eval_") as tmp:
            for seed in args.seeds:
                run = _run_seed(
                    Path(tmp),
                    script,
                    seed,
                    config,
                    mute=args.mute_mocap,
                    attempts=args.attempts,
                    sim_yaml=f"motors: {{baudrate: {args.baud}}}\n",
                )
                runs.append(run[:3])
                repeated += run[3]
    except RigError as exc:
        print(f"python -m bench.live_eval: {exc}", file=sys.stderr)
        return 1
    recordings, observations, scores = (list(column) for column in zip(*runs, strict=True))
    summary = summarise([s.name for s in script.scored], args.seeds, scores)
    report = {
        "script": script.name,
        "seeds": args.seeds,
        "estimator": str(args.estimator or DaemonSettings().estimator),
        "rate_hz": args.rate,
        "trained_rate": args.trained_rate,
        "baudrate": args.baud,
        "revision": git_revision(),
        "muted_mocap": args.mute_mocap,
        "repeated": repeated,
        "wall_s": time.monotonic() - started,
        "segments": [
            {"name": s.name, "what": s.what, "duration_s": s.duration_s, "settle_s": s.settle_s, "scored": s.scored}
            for s in script.segments
        ],
        "targets": asdict(TARGETS),
        "summary": summary,
        "runs": [
            {
                "seed": r.seed,
                "wall_s": r.wall_s,
                "simulator_lag_s": _lag(o[0]),
                "spans_s": [[a - r.spans[0][0], b - r.spans[0][0]] for a, b in r.spans],
                "scores": {k: asdict(v) for k, v in s.items()},
                "fault_ticks": fault_ticks(r, script),
                "trace": trace(r, *o),
            }
            for r, s, o in zip(recordings, scores, observations, strict=True)
        ],
    }
    text = markdown(report)
    write_report(args.out, "live", report, text)
    plot(report, args.out / "live.png")
    print(text)
    return 1 if args.strict and not summary["all_met"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
