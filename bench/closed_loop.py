"""The paper's closed-loop experiments (§IV-C) on the simulated GOAT, with the real daemon in the loop.

``python -m bench.closed_loop`` (``make closed-loop``): each run is a fresh ``goatd sim`` (its noise seed one of
``--seeds``) and a ``goatd run`` with one configuration (and the live evaluation's wider motor-reply timeouts,
bench.live_eval.LINK_YAML: a busy host must not starve the estimator of readings), commanded over Zenoh as an
operator would; ground truth is the simulator's motion capture, reduced to the compliance-centric frame exactly
as the training targets are (:func:`policy.data.frame.frame_from_keys`). Every variant runs once per seed; a cell
of the report is the mean over the seeds with its spread (min–max), the per-seed values are in the JSON.

* **Yaw tracking** (paper Fig. "yaw rate"): the circle commanded to turn in place at ``YAW_COMMAND_RAD_S`` with
  (1) a constant width of 0.5 m (the rover's) and no PID, (2) the estimated width and no PID, (3) the estimated
  width and the PID with ``control.profile: paper`` and (4) with ``control.profile: tuned``
  (goatd/control/gains.py). The figure is the steady-state error: the command minus the true yaw rate, averaged
  over the last ``yaw_scored_s`` of the turn. The paper: 0.45, 0.31 and 0.11 rad/s.
* **Broken wheel** (paper Figs. "top view" and "ghost robots"): the rover commanded straight ahead at
  ``FORWARD_M_S`` with one wheel delivering a share of its goal (the simulator's ``wheel_scale`` fault; two
  faults, ``FAULTS``), open loop (PID off), closed loop with the paper's and the tuned profile, and closed loop
  with the paper's profile and ``control.heading_hold``. The figure is the distance travelled along the start
  heading before the robot is ``OFF_COURSE_M`` off the start line (or at the end of the run, if it never is).
  Every variant drives for up to ``wheel_s`` (40 s), and a run ends ``OFF_COURSE_TAIL_S`` after the robot went
  off course: the figure is fixed by then. The paper: 300 % farther closed loop, outdoors.
* **Turn tail** (:func:`turn_tail_run`; run by bench/wind_down.py, not by this command): the rover turning while
  it drives, then told to go straight; the figure is how far it turns on, what a PID sum built for the turn does
  after it.

The targets (bench/closed_loop_report.py) are judged on the mean over the seeds, heading hold's on every seed.
Writes ``closed_loop.md``, ``closed_loop.json`` and ``closed_loop.png`` to ``--out`` (default
``reports/closed_loop``). ``--quick`` runs one seed, short drives and a subset of the variants: the test suite's
check that the experiments run end to end, not a measurement.

Exit status: 0 when the experiments ran, targets met or not (the report says which were missed); 1 when the
simulator or the daemon did not come up or died (the tail of its stderr is printed), and with ``--strict`` when a
target is missed or was not run; 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.closed_loop_report import markdown, plot, summarise
from bench.live_eval import LINK_YAML
from bench.report_files import write_report
from bench.sim.rig import Daemon, Operator, RigError, daemon, simulator
from bench.sim.truth import Estimates, Track, estimates_from_states, track_from_mocap
from goatd.base.revision import git_revision
from goatd.daemon import DaemonSettings

YAW_COMMAND_RAD_S = 0.8
FORWARD_M_S = 0.4
OFF_COURSE_M = 0.5
OFF_COURSE_TAIL_S = 2.0
"""A broken-wheel run goes on this long after the robot went off course (for the plot), then ends."""
SETTLE_S = 1.5
"""Still, after the daemon is up: the estimator's hidden state warms up on a robot at rest."""
CHECK_S = 0.5
"""How often a run checks that the simulator and the daemon still run (and a broken-wheel run its course)."""
MIN_FRAMES = 20
"""Fewer motion-capture frames than this in a scored window: the run has no ground truth (RigError)."""
TRACE_HZ = 25.0
"""Rate of the traces and paths kept in the JSON (the motion capture's 100 Hz, decimated)."""
ROBOT = "exp"


@dataclass(frozen=True, slots=True)
class Durations:
    """How long each experiment drives, s."""

    yaw_turn_s: float
    yaw_scored_s: float
    """The last this much of the turn is scored: the circle's yaw in place is uneven (per-second means wander
    ±0.2 rad/s), so a long steady stretch."""
    wheel_s: float
    """Longest broken-wheel drive (heading hold's target: never off course in it)."""


FULL = Durations(yaw_turn_s=20.0, yaw_scored_s=12.0, wheel_s=40.0)
QUICK = Durations(yaw_turn_s=5.0, yaw_scored_s=2.0, wheel_s=5.0)


@dataclass(frozen=True, slots=True)
class Variant:
    key: str
    name: str
    control: Mapping[str, Any] = field(default_factory=dict)
    """The daemon's ``control:`` section for this variant."""

    @property
    def control_yaml(self) -> str:
        return f"control: {json.dumps(dict(self.control))}\n"  # JSON is YAML's flow style


def closed(profile: str = "paper", **more: Any) -> dict[str, Any]:
    """The ``control:`` section of the estimated W and the PID with a gain profile, and any other keys."""
    return {"width_mode": "estimated", "pid_enabled": True, "profile": profile, **more}


OPEN = {"width_mode": "estimated", "pid_enabled": False}
YAW_VARIANTS = (
    Variant("fixed_w", "fixed W 0.5 m, no PID", {"width_mode": "fixed", "fixed_width_m": 0.5, "pid_enabled": False}),
    Variant("estimated_w", "estimated W, no PID", OPEN),
    Variant("pid_paper", "estimated W + PID, paper profile", closed("paper")),
    Variant("pid_tuned", "estimated W + PID, tuned profile", closed("tuned")),
)
WHEEL_VARIANTS = (
    Variant("open_loop", "open loop (no PID)", OPEN),
    Variant("pid_paper", "closed loop, paper profile", closed("paper")),
    Variant("pid_tuned", "closed loop, tuned profile", closed("tuned")),
    Variant("heading_hold", "closed loop, paper profile + heading hold", closed("paper", heading_hold=True)),
)


@dataclass(frozen=True, slots=True)
class Fault:
    key: str
    wheel: str
    factor: float

    @property
    def what(self) -> str:
        return f"{self.wheel.replace('_', '-')} wheel at {100 * self.factor:.0f} %"

    @property
    def message(self) -> dict[str, Any]:
        """The simulator's ``sim/fault`` message."""
        return {"wheel_scale": {"wheel": self.wheel, "factor": self.factor}}


FAULTS = (Fault("front_right_0.75", "front_right", 0.75), Fault("rear_left_0.6", "rear_left", 0.6))
QUICK_YAW = ("pid_paper",)
QUICK_WHEEL = {"front_right_0.75": ("heading_hold",)}
"""--quick's subset: one yaw variant, one fault with heading hold."""


# --- ground truth (bench/sim/truth.py reduces the motion capture) --------------------------------------------


def steady_yaw_error(track: Track, command_rad_s: float, start_s: float, end_s: float) -> tuple[float, float]:
    """(command − mean true yaw rate, mean true yaw rate) over [start_s, end_s] (Unix s). The mean rate is the
    least-squares slope of the heading: a time average, whatever the spacing of the frames."""
    window = (track.t_s >= start_s) & (track.t_s <= end_s)
    if window.sum() < MIN_FRAMES:
        raise RigError(f"{int(window.sum())} motion-capture frames in the scored window: no ground truth")
    slope = float(np.polyfit(track.t_s[window] - start_s, track.heading_rad[window], 1)[0])
    return command_rad_s - slope, slope


@dataclass(frozen=True, slots=True)
class Travel:
    along_m: float
    """Distance along the start heading when the robot went off course (or at the end)."""
    speed_m_s: float
    """Mean speed along the start heading until then (least-squares slope)."""
    off_course: bool
    """Whether it did go OFF_COURSE_M off the start line within the run."""
    lateral_end_m: float
    heading_change_deg: float
    duration_s: float
    max_lateral_m: float
    """Largest distance from the start line over the whole window (the lateral drift), m."""


def travel_before_off_course(track: Track, start_s: float, end_s: float, off_course_m: float) -> Travel:
    """How far the robot got along its start heading before it was ``off_course_m`` off the start line."""
    window = (track.t_s >= start_s) & (track.t_s <= end_s)
    if window.sum() < MIN_FRAMES:
        raise RigError(f"{int(window.sum())} motion-capture frames in the drive: no ground truth")
    xy, heading, t = track.xy_m[window], track.heading_rad[window], track.t_s[window]
    h0 = heading[0]
    forward = np.array([math.cos(h0), math.sin(h0)])
    left = np.array([-forward[1], forward[0]])
    d = xy - xy[0]
    along, lateral = d @ forward, d @ left
    off = np.flatnonzero(np.abs(lateral) > off_course_m)
    k = int(off[0]) if off.size else len(t) - 1
    speed = float(np.polyfit(t[: k + 1] - t[0], along[: k + 1], 1)[0]) if k >= 1 else 0.0
    return Travel(
        along_m=float(along[k]),
        speed_m_s=speed,
        off_course=bool(off.size),
        lateral_end_m=float(lateral[k]),
        heading_change_deg=math.degrees(float(heading[k] - h0)),
        duration_s=float(t[k] - t[0]),
        max_lateral_m=float(np.max(np.abs(lateral))),
    )


def _decimated(t_s: np.ndarray) -> np.ndarray:
    """Indices of frames, about TRACE_HZ of them a second."""
    step = max(1, round(1.0 / (TRACE_HZ * float(np.median(np.diff(t_s)))))) if len(t_s) > 1 else 1
    return np.arange(0, len(t_s), step)


# --- the runs ----------------------------------------------------------------------------------------------------


def _wait(run: Daemon, seconds: float) -> None:
    """Sleep ``seconds``; RigError as soon as the simulator or the daemon has exited."""
    deadline = time.time() + seconds
    while (left := deadline - time.time()) > 0:
        run.check_running()
        time.sleep(min(CHECK_S, left))
    run.check_running()


@contextmanager
def _robot(
    tmp: Path, shape: str, variant: Variant, seed: int, estimator: Path | None
) -> Iterator[tuple[Daemon, Operator]]:
    scenario = tmp / f"hold_{shape}.yaml"
    scenario.write_text(f"name: hold_{shape}\nkind: static\nduration_s: 600\nstart_shape: {shape}\n")
    config = LINK_YAML + variant.control_yaml
    if estimator is not None:
        config += f"daemon: {{estimator: {json.dumps(str(estimator.resolve()))}}}\n"
    with (
        simulator(tmp, ROBOT, "--scenario", str(scenario), "--seed", str(seed)) as sim,
        daemon(tmp, sim, config) as run,
        Operator(run.session, ROBOT) as operator,
    ):
        _wait(run, SETTLE_S)
        yield run, operator


def _coverage(estimates: Estimates, start_s: float, end_s: float) -> float:
    """Share of the daemon's ticks within [start_s, end_s] that had an estimate (a busy host loses some)."""
    ticks = (estimates.t_s >= start_s) & (estimates.t_s <= end_s)
    return float(estimates.window(start_s, end_s).sum() / ticks.sum()) if ticks.any() else math.nan


def yaw_run(
    tmp: Path, variant: Variant, seed: int, *, estimator: Path | None = None, durations: Durations = FULL
) -> dict[str, Any]:
    """The circle turning in place at YAW_COMMAND_RAD_S under ``variant``, on a simulator of noise seed ``seed``."""
    with _robot(tmp, "circle", variant, seed, estimator) as (run, operator):
        operator.command = (0.0, YAW_COMMAND_RAD_S)
        start = time.time()
        _wait(run, durations.yaw_turn_s)
        end = time.time()
        operator.command = (0.0, 0.0)
        time.sleep(0.5)
        frames, states = run.messages.all("mocap"), run.messages.all("state")
    track = track_from_mocap(frames)
    scored = end - durations.yaw_scored_s
    error, true_rate = steady_yaw_error(track, YAW_COMMAND_RAD_S, scored, end)
    estimates = estimates_from_states(states)
    window = estimates.window(scored, end)
    rate = track.yaw_rate_rad_s()
    keep = np.flatnonzero((track.t_s >= start - 1.0) & (track.t_s <= end + 0.5))
    keep = keep[_decimated(track.t_s[keep])]
    return {
        "variant": variant.key,
        "seed": seed,
        "steady_error_rad_s": error,
        "abs_error_rad_s": abs(error),
        "true_yaw_rate_rad_s": true_rate,
        "estimated_yaw_rate_rad_s": float(np.mean(estimates.ang_vel_rad_s[window, 2])) if window.any() else math.nan,
        "width_used_m": float(np.mean(estimates.width_m[window])) if window.any() else math.nan,
        "estimated_share": _coverage(estimates, scored, end),
        "trace": {
            "t_s": np.round(track.t_s[keep] - start, 3).tolist(),
            "yaw_rate_rad_s": np.round(rate[keep], 4).tolist(),
        },
    }


TAIL_LIN_M_S = 0.3
TAIL_YAW_RAD_S = 0.5
TAIL_TURN_S = 10.0
TAIL_AFTER_S = 15.0


def turn_tail_run(tmp: Path, variant: Variant, seed: int, *, estimator: Path | None = None) -> dict[str, Any]:
    """The rover driving at TAIL_LIN_M_S and turning at TAIL_YAW_RAD_S for TAIL_TURN_S, then told to go straight
    (yaw 0) for TAIL_AFTER_S: how far it turns on after the turn command ended (what a PID's sum built for the turn
    does once the turn is over), on a simulator of noise seed ``seed``."""
    with _robot(tmp, "rover", variant, seed, estimator) as (run, operator):
        operator.command = (TAIL_LIN_M_S, TAIL_YAW_RAD_S)
        start = time.time()
        _wait(run, TAIL_TURN_S)
        operator.command = (TAIL_LIN_M_S, 0.0)
        turned = time.time()
        _wait(run, TAIL_AFTER_S)
        end = time.time()
        operator.command = (0.0, 0.0)
        frames = run.messages.all("mocap")
    track = track_from_mocap(frames)
    if ((track.t_s >= turned) & (track.t_s <= end)).sum() < MIN_FRAMES:
        raise RigError("too few motion-capture frames after the turn: no ground truth")

    def at(t_s: float) -> float:
        return float(np.interp(t_s, track.t_s, track.heading_rad))

    return {
        "variant": variant.key,
        "seed": seed,
        "turn_rad": at(turned) - at(start),
        "after_rad": at(end) - at(turned),
        "after_last_5_s_rad": at(end) - at(end - 5.0),
    }


def _off_course_since(frames: Sequence[Mapping[str, Any]], start_s: float, now_s: float) -> float | None:
    """How long ago (s) the robot went OFF_COURSE_M off its start line in the frames since ``start_s``; None if
    it has not (or too few frames came yet)."""
    recent = [f for f in frames if f["t"] >= start_s]
    if len(recent) < MIN_FRAMES:
        return None
    track = track_from_mocap(recent)
    if len(track.t_s) < MIN_FRAMES:
        return None
    travel = travel_before_off_course(track, start_s, now_s, OFF_COURSE_M)
    return now_s - (float(track.t_s[0]) + travel.duration_s) if travel.off_course else None


def broken_wheel_run(
    tmp: Path,
    variant: Variant,
    fault: Fault,
    seed: int,
    *,
    estimator: Path | None = None,
    duration_s: float = FULL.wheel_s,
    stop_off_course: bool = True,
) -> dict[str, Any]:
    """The rover straight ahead at FORWARD_M_S with ``fault`` under ``variant``, for ``duration_s`` (with
    ``stop_off_course``, until OFF_COURSE_TAIL_S after it went off course), on a simulator of noise seed ``seed``."""
    with _robot(tmp, "rover", variant, seed, estimator) as (run, operator):
        run.session.put(f"goat/{ROBOT}/sim/fault", json.dumps(fault.message))
        operator.command = (FORWARD_M_S, 0.0)
        start = time.time()
        while (now := time.time()) < start + duration_s:
            _wait(run, min(CHECK_S, start + duration_s - now))
            if stop_off_course:
                since = _off_course_since(run.messages.all("mocap"), start, time.time())
                if since is not None and since >= OFF_COURSE_TAIL_S:
                    break
        end = time.time()
        operator.command = (0.0, 0.0)
        frames, states = run.messages.all("mocap"), run.messages.all("state")
    track = track_from_mocap(frames)
    travel = travel_before_off_course(track, start, end, OFF_COURSE_M)
    window = np.flatnonzero((track.t_s >= start) & (track.t_s <= end))
    path = track.xy_m[window] - track.xy_m[window][0]
    estimates = estimates_from_states(states)
    moving = estimates.window(start + 1.0, start + travel.duration_s)
    return {
        "variant": variant.key,
        "fault": fault.key,
        "seed": seed,
        **asdict(travel),
        "driven_s": end - start,
        "estimated_speed_m_s": float(np.mean(estimates.lin_vel_m_s[moving, 0])) if moving.any() else math.nan,
        "estimated_share": _coverage(estimates, start, end),
        "path_xy_m": np.round(path[_decimated(track.t_s[window])], 4).tolist(),
        "start_heading_rad": float(track.heading_rad[window][0]),
    }


# --- the command -------------------------------------------------------------------------------------------------


def run_all(
    tmp: Path, seeds: Sequence[int], *, quick: bool, estimator: Path | None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Every variant's run on every seed: (yaw runs, broken-wheel runs), in the order they ran."""
    durations = QUICK if quick else FULL
    yaw_variants = [v for v in YAW_VARIANTS if not quick or v.key in QUICK_YAW]
    wheel_runs = [
        (fault, v) for fault in FAULTS for v in WHEEL_VARIANTS if not quick or v.key in QUICK_WHEEL.get(fault.key, ())
    ]
    yaw, wheel = [], []
    for seed in seeds:
        for variant in yaw_variants:
            print(f"closed-loop: seed {seed}, yaw tracking, {variant.name}", file=sys.stderr, flush=True)
            yaw.append(yaw_run(tmp, variant, seed, estimator=estimator, durations=durations))
        for fault, variant in wheel_runs:
            print(f"closed-loop: seed {seed}, {fault.what}, {variant.name}", file=sys.stderr, flush=True)
            wheel.append(broken_wheel_run(tmp, variant, fault, seed, estimator=estimator, duration_s=durations.wheel_s))
    return yaw, wheel


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.closed_loop", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("reports/closed_loop"))
    parser.add_argument("--estimator", type=Path, help="estimator artefact (default: the shipped one)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="the simulator's noise seeds")
    parser.add_argument("--quick", action="store_true", help="the first seed, short drives, a subset of variants")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a target is missed or was not run")
    args = parser.parse_args(argv)
    seeds = args.seeds[:1] if args.quick else args.seeds
    started = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="closed_loop_") as tmp:
            yaw, wheel = run_all(Path(tmp), seeds, quick=args.quick, estimator=args.estimator)
    except RigError as exc:
        print(f"python -m bench.closed_loop: {exc}", file=sys.stderr)
        return 1
    durations = QUICK if args.quick else FULL
    report: dict[str, Any] = {
        "seeds": seeds,
        "quick": args.quick,
        "estimator": str(args.estimator or DaemonSettings().estimator),
        "revision": git_revision(),
        "wall_s": time.monotonic() - started,
        "durations": asdict(durations),
        "yaw_command_rad_s": YAW_COMMAND_RAD_S,
        "forward_m_s": FORWARD_M_S,
        "off_course_m": OFF_COURSE_M,
        "variants": {
            "yaw": [{"key": v.key, "name": v.name, "control": dict(v.control)} for v in YAW_VARIANTS],
            "broken_wheel": [{"key": v.key, "name": v.name, "control": dict(v.control)} for v in WHEEL_VARIANTS],
        },
        "faults": [{"key": f.key, "what": f.what, **f.message["wheel_scale"]} for f in FAULTS],
        "yaw": yaw,
        "broken_wheel": wheel,
    }
    report["summary"] = summarise(report)
    text = markdown(report)
    write_report(args.out, "closed_loop", report, text)
    plot(report, args.out / "closed_loop.png")
    print(text)
    return 1 if args.strict and not report["summary"]["all_met"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
