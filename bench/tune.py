"""A seeded tuning run of the yaw loop's gains on the closed-loop experiments: ``python -m bench.tune``
(``make tune``).

The yaw loop's K_p, K_i and K_d (eq. 3, per step at 20 Hz; the anti-windup limit stays at INTEGRAL_LIMIT and
the forward loop keeps the paper's gains: tuning it too would double the runs) are searched within ``BOUNDS``,
each candidate scored through bench/closed_loop.py's own run functions on a fresh ``goatd sim`` and ``goatd run``
with the candidate's gains as the ``control.yaw`` override of the tuned profile (estimated W, PID on; the paper's
forward gains and the tuned profile's wind-down α, 0.95, the α the shipped winner was searched with):

    score = |e_yaw| / YAW_SCALE_RAD_S + d_lat / DRIFT_SCALE_M

* e_yaw: the steady-state yaw error of the circle turning in place at 0.8 rad/s (command minus the true mean
  rate over the last ``TUNE.yaw_scored_s`` of a ``TUNE.yaw_turn_s`` turn), scaled by the tuned profile's target;
* d_lat: the broken-wheel lateral drift, the largest distance from the start line of the rover driving straight
  at 0.4 m/s for ``TUNE.wheel_s`` with the front-right wheel at 75 %, scaled by the off-course distance.

Each term is 1 at its target or limit; lower is better. The search (:func:`search`, which knows nothing of the rig)
is seeded (``--search-seed``) and runs on the first of ``--seeds``: the start points (the paper's and the tuned
profile's yaw gains), ``--random`` points drawn log-uniformly within the bounds, and ``--rounds`` of coordinate
search around the best so far (each gain up and down by a step in log-space, the step halved every round). The
best ``--finalists`` are then scored on every seed, and the one with the lowest mean wins. Gains are rounded to
three significant figures before they are run, so the winner is exactly what was measured.

Budget: about 16 candidate-seed scores (2 start + 4 random + one round of up to 6, then 2 finalists × 2 more
seeds), each two runs of about 55 s with their bring-ups: about 15 minutes on 2 cores (more on a busy host).
Writes ``tune.md`` and ``tune.json`` (every candidate, its score and terms per seed, the finalists, the winner) to
``--out`` (default ``reports/tune``) and prints the winner as the values for goatd/control/gains.py's tuned
profile. Exit status: 0 when the run finished; 1 when the simulator or the daemon did not come up or died (the
tail of its stderr printed); 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.closed_loop import FAULTS, OFF_COURSE_M, QUICK, Durations, Variant, broken_wheel_run, closed, yaw_run
from bench.report_files import write_report
from bench.sim.rig import RigError
from goatd.base.revision import git_revision
from goatd.control.gains import PAPER_GAINS, TUNED_GAINS
from goatd.daemon import DaemonSettings

YAW_SCALE_RAD_S = 0.05
"""The tuned profile's yaw-tracking target."""
DRIFT_SCALE_M = OFF_COURSE_M
INTEGRAL_LIMIT = PAPER_GAINS.yaw.integral_limit
TUNE = Durations(yaw_turn_s=14.0, yaw_scored_s=8.0, wheel_s=15.0)
"""Shorter than the experiments' (20 s turn, 12 s scored; 40 s drive): the search ranks, make closed-loop measures."""
FAULT = FAULTS[0]


@dataclass(frozen=True, slots=True)
class Bound:
    """A gain's search range; searched in log-space when ``log``."""

    name: str
    low: float
    high: float
    log: bool = True

    def to_unit(self, value: float) -> float:
        if self.log:
            return (math.log(value) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (value - self.low) / (self.high - self.low)

    def from_unit(self, u: float) -> float:
        """The gain at ``u`` (clipped to [0, 1]) of the range, rounded to three significant figures (monotonic,
        so it stays within the bounds)."""
        u = min(1.0, max(0.0, u))
        value = (
            math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
            if self.log
            else (self.low + u * (self.high - self.low))
        )
        return min(self.high, max(self.low, float(f"{value:.3g}")))


BOUNDS = (Bound("kp", 0.5, 5.0), Bound("ki", 0.005, 0.5), Bound("kd", 0.001, 0.1))
"""The yaw loop's gains, per step at 20 Hz (goatd.control.gains allows kp ≤ 20, ki and kd ≤ 10)."""
START = (
    {"kp": PAPER_GAINS.yaw.kp, "ki": PAPER_GAINS.yaw.ki, "kd": PAPER_GAINS.yaw.kd},
    {"kp": TUNED_GAINS.yaw.kp, "ki": TUNED_GAINS.yaw.ki, "kd": TUNED_GAINS.yaw.kd},
)


@dataclass(frozen=True, slots=True)
class Score:
    """One candidate on one seed: the score (lower is better) and the terms it was made of."""

    value: float
    parts: Mapping[str, float] = field(default_factory=dict)


ScoreFunction = Callable[[Mapping[str, float], int], Score]
"""(gains by name, seed) -> Score."""


@dataclass
class Candidate:
    index: int
    stage: str
    """start, random, or refine N (the round)."""
    gains: dict[str, float]
    scores: dict[int, Score] = field(default_factory=dict)
    """By seed."""

    @property
    def mean(self) -> float:
        return float(np.mean([s.value for s in self.scores.values()]))


@dataclass
class Search:
    """A finished search: every candidate in the order they were scored, the finalists and the winner (indices)."""

    candidates: list[Candidate]
    finalists: list[int]
    winner: int
    seeds: list[int]


def search(
    score: ScoreFunction,
    bounds: Sequence[Bound],
    seeds: Sequence[int],
    *,
    rng_seed: int,
    start: Sequence[Mapping[str, float]] = (),
    random_n: int = 4,
    rounds: int = 1,
    step: float = 0.15,
    finalists: int = 2,
    on_score: Callable[[Candidate, int], None] = lambda c, s: None,
) -> Search:
    """Minimise ``score`` over ``bounds`` on ``seeds[0]`` (start points, ``random_n`` seeded random points, then
    ``rounds`` of coordinate search from the best with a unit-range ``step`` halved each round), then score the
    best ``finalists`` on every seed; the winner has the lowest mean. A point already scored is not scored again.
    ``on_score`` is told of every score as it comes (progress)."""
    if not seeds:
        raise ValueError("search needs at least one seed")
    rng = np.random.default_rng(rng_seed)
    names = [b.name for b in bounds]
    candidates: list[Candidate] = []
    seen: dict[tuple[float, ...], Candidate] = {}

    def scored(gains: Mapping[str, float], stage: str) -> Candidate:
        point = tuple(b.from_unit(b.to_unit(min(b.high, max(b.low, gains[b.name])))) for b in bounds)
        if point in seen:
            return seen[point]
        candidate = Candidate(len(candidates), stage, dict(zip(names, point, strict=True)))
        candidate.scores[seeds[0]] = score(candidate.gains, seeds[0])
        on_score(candidate, seeds[0])
        candidates.append(candidate)
        seen[point] = candidate
        return candidate

    for gains in start:
        scored(gains, "start")
    for _ in range(random_n):
        scored({b.name: b.from_unit(float(rng.uniform())) for b in bounds}, "random")
    for r in range(rounds):
        best = min(candidates, key=lambda c: c.scores[seeds[0]].value)
        for b in bounds:
            u = b.to_unit(best.gains[b.name])
            tries = [
                scored({**best.gains, b.name: b.from_unit(u + sign * step)}, f"refine {r + 1}") for sign in (1, -1)
            ]
            best = min([best, *tries], key=lambda c: c.scores[seeds[0]].value)
        step /= 2
    ranked = sorted(candidates, key=lambda c: (c.scores[seeds[0]].value, c.index))[: max(1, finalists)]
    for candidate in ranked:
        for seed in seeds[1:]:
            if seed not in candidate.scores:
                candidate.scores[seed] = score(candidate.gains, seed)
                on_score(candidate, seed)
    winner = min(ranked, key=lambda c: (c.mean, c.index))
    return Search(candidates, [c.index for c in ranked], winner.index, list(seeds))


# --- scoring on the rig ---------------------------------------------------------------------------------------


def rig_score(tmp: Path, *, estimator: Path | None, durations: Durations) -> ScoreFunction:
    """The score of the module docstring, through bench/closed_loop.py's yaw and broken-wheel runs."""

    def score(gains: Mapping[str, float], seed: int) -> Score:
        yaw = {**gains, "integral_limit": INTEGRAL_LIMIT}
        variant = Variant("candidate", f"candidate {gains}", closed("tuned", yaw=yaw))
        turn = yaw_run(tmp, variant, seed, estimator=estimator, durations=durations)
        drive = broken_wheel_run(
            tmp, variant, FAULT, seed, estimator=estimator, duration_s=durations.wheel_s, stop_off_course=False
        )
        parts = {
            "yaw_abs_error_rad_s": turn["abs_error_rad_s"],
            "max_lateral_m": drive["max_lateral_m"],
            "along_m": drive["along_m"],
            "estimated_share": min(turn["estimated_share"], drive["estimated_share"]),
        }
        value = parts["yaw_abs_error_rad_s"] / YAW_SCALE_RAD_S + parts["max_lateral_m"] / DRIFT_SCALE_M
        return Score(value, parts)

    return score


# --- the report ---------------------------------------------------------------------------------------------------


def winner_text(gains: Mapping[str, float]) -> str:
    """The winner as the values to put into goatd/control/gains.py's tuned profile, in Python and as the YAML of a
    config that sets the same profile."""
    yaw = {**{k: gains[k] for k in ("kp", "ki", "kd")}, "integral_limit": INTEGRAL_LIMIT}
    forward = asdict(PAPER_GAINS.forward)

    def flow(values: Mapping[str, float]) -> str:
        return "{" + ", ".join(f"{k}: {v:g}" for k, v in values.items()) + "}"

    python = ", ".join(f"{k}={v:g}" for k, v in yaw.items())
    return (
        f"TUNED_GAINS = GainProfile(forward=PAPER_GAINS.forward, yaw=PidGainsSettings({python}), "
        f"wind_down={TUNED_GAINS.wind_down:g})\n"
        f"control: {{profile: tuned, profiles: {{tuned: {{forward: {flow(forward)}, yaw: {flow(yaw)}, "
        f"wind_down: {TUNED_GAINS.wind_down:g}}}}}}}"
    )


def report(result: Search, bounds: Sequence[Bound], settings: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON report: the search's settings, every candidate with its score per seed, the winner."""
    return {
        **settings,
        "bounds": [asdict(b) for b in bounds],
        "seeds": result.seeds,
        "candidates": [
            {
                "index": c.index,
                "stage": c.stage,
                "gains": c.gains,
                "scores": [{"seed": seed, "score": s.value, **s.parts} for seed, s in sorted(c.scores.items())],
                "mean": c.mean,
                "finalist": c.index in result.finalists,
            }
            for c in result.candidates
        ],
        "finalists": result.finalists,
        "winner": {
            "index": result.winner,
            "gains": result.candidates[result.winner].gains,
            "mean": result.candidates[result.winner].mean,
        },
    }


def markdown(tune: Mapping[str, Any]) -> str:
    names = [b["name"] for b in tune["bounds"]]
    winner = tune["winner"]
    lines = [
        "# Tuning the yaw loop on the closed-loop experiments (`python -m bench.tune`)",
        "",
        f"Revision {tune.get('revision', '?')}, estimator `{tune.get('estimator', '?')}`, search seed "
        f"{tune.get('search_seed', '?')}, seeds {' '.join(map(str, tune['seeds']))} (the search on the first), "
        f"{tune.get('wall_s', math.nan) / 60:.1f} min wall. Score = |yaw error| / {YAW_SCALE_RAD_S:g} rad/s + "
        f"largest lateral drift / {DRIFT_SCALE_M:g} m (each term 1 at its target); lower is better. Bounds: "
        + ", ".join(f"{b['name']} {b['low']:g}–{b['high']:g}" for b in tune["bounds"])
        + ".",
        "",
        f"| # | stage | {' | '.join(names)} | score per seed (yaw error rad/s, drift m) | mean | |",
        f"|---|---|{'---|' * len(names)}---|---|---|",
    ]
    for c in tune["candidates"]:
        per_seed = "; ".join(
            f"{s['seed']}: {s['score']:.2f}"
            + (f" ({s['yaw_abs_error_rad_s']:.3f}, {s['max_lateral_m']:.2f})" if "max_lateral_m" in s else "")
            for s in c["scores"]
        )
        mark = "**winner**" if c["index"] == winner["index"] else ("finalist" if c["finalist"] else "")
        gains = " | ".join(f"{c['gains'][n]:g}" for n in names)
        lines.append(f"| {c['index']} | {c['stage']} | {gains} | {per_seed} | {c['mean']:.2f} | {mark} |")
    lines += [
        "",
        f"Winner: candidate {winner['index']}, mean score {winner['mean']:.2f}.",
        "",
        "```",
        winner_text(winner["gains"]),
        "```",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.tune", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("reports/tune"))
    parser.add_argument("--estimator", type=Path, help="estimator artefact (default: the shipped one)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="simulator noise seeds")
    parser.add_argument("--search-seed", type=int, default=0, help="seed of the random points")
    parser.add_argument("--random", type=int, default=4, help="random points after the start points")
    parser.add_argument("--rounds", type=int, default=1, help="rounds of coordinate search")
    parser.add_argument("--finalists", type=int, default=2, help="best candidates scored on every seed")
    parser.add_argument("--quick", action="store_true", help="a smoke run: the start points, short drives, one seed")
    args = parser.parse_args(argv)
    if min(args.random, args.rounds) < 0 or args.finalists < 1:
        parser.error("--random and --rounds must be >= 0, --finalists >= 1")
    seeds, durations = (args.seeds[:1], QUICK) if args.quick else (args.seeds, TUNE)
    random_n, rounds = (0, 0) if args.quick else (args.random, args.rounds)
    started = time.monotonic()

    def progress(c: Candidate, seed: int) -> None:
        print(
            f"tune: candidate {c.index} ({c.stage}) {c.gains}, seed {seed}: {c.scores[seed].value:.3f}",
            file=sys.stderr,
            flush=True,
        )

    try:
        with tempfile.TemporaryDirectory(prefix="tune_") as tmp:
            score = rig_score(Path(tmp), estimator=args.estimator, durations=durations)
            result = search(
                score,
                BOUNDS,
                seeds,
                rng_seed=args.search_seed,
                start=START,
                random_n=random_n,
                rounds=rounds,
                finalists=args.finalists,
                on_score=progress,
            )
    except RigError as exc:
        print(f"python -m bench.tune: {exc}", file=sys.stderr)
        return 1
    settings = {
        "revision": git_revision(),
        "estimator": str(args.estimator or DaemonSettings().estimator),
        "search_seed": args.search_seed,
        "random": random_n,
        "rounds": rounds,
        "finalists": args.finalists,
        "quick": args.quick,
        "durations": asdict(durations),
        "fault": FAULT.key,
        "wall_s": time.monotonic() - started,
    }
    tune = report(result, BOUNDS, settings)
    text = markdown(tune)
    write_report(args.out, "tune", tune, text, indent=1)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
